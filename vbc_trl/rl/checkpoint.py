"""Self-describing training checkpoints on top of ``torchrl.checkpoint``.

A checkpoint is one archive file holding the policy, optimiser and scheduler states (and the
value network's, for learners that have one), the trainer's global RNG state, and four JSON
parts: ``progress`` (epoch, frames, and the
learning curve so far as ``history``, one ``{epoch, return, success_rate}`` per epoch), ``config``
(the resolved recipe config), ``env`` (what ``make_env`` and ``make_actor_of_kind`` need to
rebuild policy and env, and the ``learner`` that trained it) and ``metrics`` (the last epoch's). TorchRL writes it to a staging
name and renames it, so a crash never leaves a half-written checkpoint behind.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.checkpoint import Checkpoint, CheckpointError, GlobalRNGState
from torchrl.data import Unbounded

from .actors import make_actor_of_kind

_JSON_PARTS = ("progress", "config", "env", "metrics")


def _checkpoint(actor=None, optimizer=None, scheduler=None, rng=True, critic=None, **parts) -> Checkpoint:
    components = {"policy": actor, "value": critic, "optimizer": optimizer, "scheduler": scheduler}
    components = {k: v for k, v in components.items() if v is not None}
    if rng:
        components["rng"] = GlobalRNGState()
    components.update(parts)
    return Checkpoint(format="archive", **components)


def save_checkpoint(
    path: str | Path,
    *,
    actor,
    optimizer,
    scheduler,
    progress: dict,
    config: dict,
    env: dict,
    metrics: dict,
    critic=None,
) -> Path:
    """Write a checkpoint atomically; returns its path."""
    ckpt = _checkpoint(
        actor, optimizer, scheduler, critic=critic, progress=progress, config=config, env=env,
        metrics=metrics,
    )
    return ckpt.save(path)


def read_checkpoint(path: str | Path) -> dict:
    """The JSON parts of a checkpoint (``progress``, ``config``, ``env``, ``metrics``),
    without touching any live object. Raises ``ValueError`` naming the path if it is not a
    readable checkpoint."""
    path = Path(path)
    if not path.is_file() and not path.is_dir():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    try:
        return {name: Checkpoint.read_component(path, name) for name in _JSON_PARTS}
    except (CheckpointError, OSError, KeyError, ValueError) as err:
        raise ValueError(f"checkpoint {str(path)!r} is not a readable vbc-trl checkpoint: {err}") from None


def restore_checkpoint(path: str | Path, *, actor, optimizer=None, scheduler=None, rng=True,
                       critic=None) -> dict:
    """Load states into the given live objects (and the global RNG when ``rng``); returns
    the JSON parts as ``read_checkpoint`` does."""
    info = read_checkpoint(path)
    parts = {name: {} for name in _JSON_PARTS}
    _checkpoint(actor, optimizer, scheduler, rng=rng, critic=critic, **parts).load(path)
    return info


def actor_from_checkpoint(path: str | Path) -> tuple[torch.nn.Module, dict]:
    """Rebuild the trained policy from a checkpoint alone; returns it with the ``env`` part,
    whose ``make_env`` entry holds the arguments of the env it was trained on."""
    info = read_checkpoint(path)
    env = info["env"]
    actor = make_actor_of_kind(
        Unbounded(shape=(env["observation_dim"],)), Unbounded(shape=(env["action_dim"],)), env
    )
    _checkpoint(actor, rng=False).load(path, components=["policy"])
    return actor, env
