"""Builders for the DSPG recipe: env factories, optimiser, LR schedule, exploration schedule,
logger and seeds. The recipe (``recipes/dspg.py``) only wires them; its config is checked by
``vbc_trl.config`` first."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from torchrl.record.loggers import Logger

from .env import make_env


def env_kwargs(cfg: Mapping) -> dict:
    """The ``make_env`` arguments of the training env (stored in checkpoints)."""
    e = cfg["env"]
    return {
        "scenario": e["scenario"],
        "features": e["features"],
        "batch_size": int(e["batch_size"]),
        "dynamics": "on" if e["dynamics"] in (True, "on") else "off",
        "gain": float(e["gain"]),
        "max_steps": int(e["max_steps"]),
        "reward_scale": float(cfg["loss"]["reward_scale"]),
        "failure_reward": float(cfg["loss"]["failure_reward"]),
    }


def env_factory(kwargs: Mapping, seed: int) -> functools.partial:
    """A picklable env factory: workers build their own env (and PyBullet clients)."""
    return functools.partial(make_env, seed=seed, **kwargs)


def derive_seed(seed: int, *key: int) -> int:
    """A 32-bit seed for stream ``key`` of run ``seed``; distinct keys give independent,
    non-overlapping numpy streams (``SeedSequence`` spawning)."""
    sequence = np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))
    return int(sequence.generate_state(1)[0])


def make_optimizer(cfg: Mapping, params) -> torch.optim.Optimizer:
    """SGD is the plain gradient step of eq. 12; Adam is offered as an option."""
    lr = float(cfg["optim"]["lr_max"])
    if cfg["optim"]["name"] == "adam":
        return torch.optim.Adam(params, lr=lr)
    return torch.optim.SGD(params, lr=lr)


def make_scheduler(cfg: Mapping, optimizer) -> torch.optim.lr_scheduler.CosineAnnealingLR:
    """Eq. 13: cosine annealing from lr_max to lr_min over T_max = optim.epochs epochs."""
    return torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=int(cfg["optim"]["epochs"]), eta_min=float(cfg["optim"]["lr_min"])
    )


def cosine_lr(epoch: int, *, lr_max: float, lr_min: float, epochs: int) -> float:
    """Eq. 13 in closed form, for checks and docs."""
    return lr_min + 0.5 * (1.0 + math.cos(math.pi * epoch / epochs)) * (lr_max - lr_min)


def exploration_std(cfg: Mapping, epoch: int) -> float:
    """Eq. 14's noise std at ``epoch``: linear from policy.std to policy.std_final."""
    start, end = float(cfg["policy"]["std"]), float(cfg["policy"]["std_final"])
    frac = min(1.0, epoch / max(1, int(cfg["optim"]["epochs"]) - 1))
    return start + (end - start) * frac


def make_logger(cfg: Mapping, run_dir: Path) -> Logger | None:
    backend = cfg["logger"]["backend"] or ""
    if not backend:
        return None
    from torchrl.record.loggers import get_logger

    return get_logger(backend, logger_name=str(run_dir), experiment_name="logs")
