"""vbc-trl: learned image-based visual servoing with TorchRL.

The package follows the data, one room above the other (``docs/architecture.md``)::

    store/       the ground, standard library only: every option list and check, atomic
                 files, a checkpoint as an archive of plain data (layout, integrity, signature)
    sim/         the world without TorchRL: camera, target, scene, features, motion, dynamics,
                 streams, scenarios and the batched simulator
    control/     the servo law and the classical controllers, the closed loop, eq. 15/17 and
                 numpy rollouts to EpisodeRecord
    deploy/      an exported policy's controller for a robot, its files checked first (numpy,
                 onnx and onnxruntime)
    gymnasium_env/  the same env for Gymnasium (``vbc_trl/VisualServo-v0``), no torch
    rl/          TorchRL: the env, actors, losses, episodes, collectors, Ray, training,
                 checkpoints, the policy's export
    evaluation/  rollouts of any policy on seeded starts, oracle, metrics, statistics, starts,
                 plots, MCAP, reports
    runs/        the run machinery: typed configs and their checks, the command line, a
                 training session, seed run directories, resume=, run states
    recipes/     the recipes' mains and their Hydra configs (console scripts ``vbc-*``)

The scenarios and the robot's URDF are ``envs/`` at the top of the clone (``vbc_trl/envs``
in an installed wheel).

The names below are loaded from their modules on first use, so that importing a light part
(``vbc_trl.runs.config``, ``vbc_trl.control.law``) does not load torch, TorchRL and PyBullet.
"""

from __future__ import annotations

import importlib

from .gymnasium_env.registration import register_when_gymnasium_loads

#: public name -> the submodule that defines it
_EXPORTS = {
    "CameraIntrinsics": "sim.camera",
    "Cycle": "control.loop",
    "DSPGLoss": "rl.loss",
    "DynamicsConfig": "sim.dynamics",
    "EpisodeAssembler": "rl.episodes",
    "EpisodeRecord": "control.record",
    "Classical": "control.controllers",
    "controller_from_name": "control.controllers",
    "Scenario": "sim.scenarios",
    "ServoLoop": "control.loop",
    "ServoController": "deploy.controller",
    "ServoSimulator": "sim.simulator",
    "SimConfig": "sim.sim_config",
    "StartNotVisibleError": "sim.visibility",
    "VisualServoEnv": "rl.env",
    "VisualServoGymEnv": "gymnasium_env.servo_env",
    "action_to_mix": "control.mix",
    "control_law": "control.law",
    "evaluate": "evaluation.rollouts",
    "fixed_mix_policy": "rl.actors",
    "interaction_matrix": "control.interaction",
    "load_scenario": "sim.scenarios",
    "make_dspg_actor": "rl.actors",
    "make_env": "rl.env",
    "make_loop": "control.loop",
    "make_sim": "sim.simulator",
    "mix_to_action": "control.mix",
    "policy_from_name": "rl.actors",
    "reward_to_go": "rl.loss",
    "rollout": "control.rollout",
    "set_exploration_std": "rl.actors",
}

__all__ = sorted(_EXPORTS)

register_when_gymnasium_loads()  # gymnasium.make("vbc_trl/VisualServo-v0"), once Gymnasium is imported


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
