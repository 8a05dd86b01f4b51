"""A checkpoint's deterministic policy out of Python's training stack: a ``torch.export``
program (``policy.pt2``), the same program as ONNX (``policy.onnx``, through the dynamo
exporter, which needs onnxscript) and ``controller.json``, what ``vbc_trl.deploy``'s
``ServoController`` needs to run it with the servo law on numpy and onnxruntime alone.

The exported network is the actor's mean (``actors.mean_network``), ``observation (B, O)
float32 -> action (B, A) float32`` with a dynamic batch. Before anything is written, the
export checks that onnxruntime gives the torch policy's deterministic action on random
observations within ``ONNX_TOLERANCE``, relative to the action or absolute below 1 (a
float32 action of 1,500, as a policy saturated at ``x = 1`` gives, is only resolved to
1e-4). The folder is written atomically (``vbc_trl.store.files.atomic_folder``).
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..deploy.spec import ONNX_FILE, ControllerSpec
from ..store.files import atomic_folder
from .actors import mean_network
from .checkpoint import CheckpointSource, actor_from_checkpoint, open_checkpoint, read_checkpoint
from .env import VisualServoEnv, make_env

PROGRAM_FILE = "policy.pt2"
#: The largest difference allowed between onnxruntime's and torch's actions, per unit of
#: ``max(1, |action|)``.
ONNX_TOLERANCE = 1e-6
#: Random observations of the ONNX check.
CHECK_OBSERVATIONS = 256


class DeterministicPolicy(torch.nn.Module):
    """``observation -> action``: an actor's mean network with one named input (TorchRL's
    ``MLP`` takes ``*inputs``, which ``torch.export`` would see as a tuple)."""

    def __init__(self, actor: torch.nn.Module) -> None:
        super().__init__()
        self.network = mean_network(actor)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.network(observation)


def export_program(actor: torch.nn.Module, observation_dim: int) -> torch.export.ExportedProgram:
    """The actor's deterministic action as a ``torch.export`` program with a dynamic batch."""
    example = torch.zeros(2, observation_dim)
    return torch.export.export(DeterministicPolicy(actor).eval(), (example,),
                               dynamic_shapes={"observation": {0: torch.export.Dim("batch")}})


@contextlib.contextmanager
def _quiet_torch_internals():
    """Silence what torch 2.13 says about itself while exporting: that torchvision's operators
    are not registered (the policy uses none) and its own pytree deprecation."""
    registration = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registration.level
    registration.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*LeafSpec.*", category=FutureWarning)
            yield
    finally:
        registration.setLevel(level)


def save_onnx(program: torch.export.ExportedProgram, path: Path) -> None:
    """``program`` as ONNX (inputs ``observation``, outputs ``action``) at ``path``."""
    with _quiet_torch_internals():
        onnx_program = torch.onnx.export(program, dynamo=True, input_names=["observation"],
                                         output_names=["action"], verbose=False)
    onnx_program.save(str(path))


def onnx_difference(actor: torch.nn.Module, onnx_path: Path, observation_dim: int, *, seed: int = 0) -> float:
    """The largest ``|onnxruntime - torch| / max(1, |torch|)`` over ``CHECK_OBSERVATIONS``
    random observations (standard normal, seeded), torch being the actor's deterministic
    action through TorchRL."""
    import onnxruntime

    generator = torch.Generator().manual_seed(seed)
    observation = torch.randn(CHECK_OBSERVATIONS, observation_dim, generator=generator)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(TensorDict(observation=observation, batch_size=[CHECK_OBSERVATIONS]))
    session = onnxruntime.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    onnx_action = session.run(None, {"observation": observation.numpy()})[0]
    torch_action = td["action"].numpy().astype(np.float64)
    return float((np.abs(onnx_action - torch_action) / np.maximum(1.0, np.abs(torch_action))).max())


def controller_spec(env: VisualServoEnv, meta: dict, source: dict) -> ControllerSpec:
    """``controller.json`` of a policy trained on ``env`` (checkpoint ``env`` part ``meta``),
    read from the env's own loop, simulator and camera."""
    sim, signals = env.sim, env.loop.signals
    camera = sim.camera
    depth_star = np.asarray(sim.depth_star, dtype=np.float64)
    return ControllerSpec(
        observation=signals.observation, action=env.actions.action, motion=env.config.motion,
        camera={"width": camera.width, "height": camera.height, "fx": camera.fx, "fy": camera.fy,
                "cx": camera.cx, "cy": camera.cy},
        s_star=sim.s_star.tolist(), depth_star=depth_star.tolist(),
        control_period=float(env.config.control_period), gain=float(env.loop.gain),
        gain_min=env.actions.gain_min, gain_max=env.actions.gain_max, mix=env.actions.mix,
        base=env.actions.base, residual_scale=env.actions.residual_scale,
        w_fluctuation=float(signals.w_fluctuation), observation_dim=int(meta["observation_dim"]),
        action_dim=int(meta["action_dim"]), twist_dim=int(sim.motion.twist_dim), source=source,
    )


def export_checkpoint(checkpoint: CheckpointSource, out_dir: str | Path) -> Path:
    """Write ``policy.pt2``, ``policy.onnx`` and ``controller.json`` of ``checkpoint`` (a path,
    or the ``VerifiedArchive`` of a read done before) into ``out_dir`` at once (replacing what
    is there: the caller decides whether it may); returns ``out_dir``. The checkpoint is read
    once. Raises ``ValueError`` on an unreadable checkpoint, ``RuntimeError`` if the ONNX
    policy is not the torch one."""
    archive = open_checkpoint(checkpoint)
    info = read_checkpoint(archive)
    actor, meta = actor_from_checkpoint(archive)
    make_env_kwargs = {**meta["make_env"], "batch_size": 1}
    env = make_env(**make_env_kwargs)
    try:
        source = {"checkpoint": str(archive.path.resolve()), "learner": meta.get("learner", "dspg"),
                  "epoch": info["progress"].get("epoch"), "scenario": make_env_kwargs["scenario"],
                  "features": make_env_kwargs["features"]}
        spec = controller_spec(env, meta, source)
    finally:
        env.close()
    program = export_program(actor, spec.observation_dim)
    with atomic_folder(out_dir) as folder:
        with _quiet_torch_internals():
            torch.export.save(program, folder / PROGRAM_FILE)
        save_onnx(program, folder / ONNX_FILE)
        difference = onnx_difference(actor, folder / ONNX_FILE, spec.observation_dim)
        if not difference <= ONNX_TOLERANCE:
            raise RuntimeError(f"the ONNX policy differs from the torch policy by {difference:.3g} "
                               f"(allowed {ONNX_TOLERANCE:g})")
        spec.write(folder)
    return Path(out_dir)
