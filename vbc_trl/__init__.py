"""vbc-trl: learned Jacobian mixing for image-based visual servoing, with TorchRL.

The names below are loaded from their modules on first use, so that importing a light part
(``vbc_trl.cli``, ``vbc_trl.servo``) does not load torch, TorchRL and PyBullet.
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_EXPORTS = {
    "CameraIntrinsics": "servo",
    "DSPGLoss": "loss",
    "DynamicsConfig": "dynamics",
    "EpisodeAssembler": "episodes",
    "EpisodeRecord": "records",
    "InteractionMatrixType": "servo",
    "Scenario": "scenarios",
    "ServoSimulator": "simulator",
    "SimConfig": "simulator",
    "StartNotVisibleError": "simulator",
    "VisualServoEnv": "env",
    "action_to_mix": "mix",
    "control_law": "servo",
    "evaluate": "evaluation",
    "fixed_mix_policy": "policies",
    "interaction_matrix": "servo",
    "load_scenario": "scenarios",
    "make_dspg_actor": "policies",
    "make_env": "env",
    "mix_to_action": "mix",
    "policy_from_name": "policies",
    "reward_to_go": "loss",
    "set_exploration_std": "policies",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
