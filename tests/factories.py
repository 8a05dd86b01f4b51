"""Objects several test modules build: a valid ``EpisodeRecord`` with fields to override,
and a recipe's default config with dotted-key overrides."""

import copy
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from vbc_trl.control.record import EpisodeRecord
from vbc_trl.recipes import CONFIG_DIR


def make_record(cycles: int = 3, **overrides) -> EpisodeRecord:
    """A valid record of ``cycles`` cycles: two markers sliding straight onto their goals in
    a 64x48 image, the robot driving along x. Any field can be overridden."""
    T = cycles
    s_star = np.array([[40.0, 30.0], [20.0, 30.0]])
    start = s_star + np.array([[-12.0, -9.0], [10.0, -6.0]])
    alpha = np.linspace(0.0, 1.0, T + 1)[:, None, None]
    fields = {
        "method": "A",
        "start_pose": [0.0, 0.0, 0.0],
        "goal_pose": [0.3, 0.0, 0.5],
        "s": start + alpha * (s_star - start),
        "s_star": s_star,
        "found": np.ones((T + 1, 2), dtype=bool),
        "pose": np.linspace([0.0, 0.0, 0.0], [0.3, 0.0, 0.5], T + 1),
        "twist": np.tile([0.1, 0.0, 0.05], (T, 1)),
        "mix": np.linspace(0.2, 0.8, T),
        "gain": np.linspace(0.5, 0.3, T),
        "reward": -np.ones(T),
        "error_px": np.linspace(13.0, 0.0, T + 1),
        "success": True,
        "lost": False,
        "truncated": False,
        "cycles": T,
        "dt": 0.1,
        "image_size": (64, 48),
    }
    fields.update(overrides)
    return EpisodeRecord(**fields)


def recipe_config(name: str = "dspg") -> dict:
    """``vbc_trl/recipes/config/<name>.yaml`` as the recipe composes it (with
    ``common.yaml``), as a plain dict with its interpolations resolved."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name=name)
    return OmegaConf.to_container(cfg, resolve=True)


def with_overrides(base: dict, **overrides) -> dict:
    """A copy of ``base`` with dotted-key overrides: ``with_overrides(b, **{"loss.gamma": 1})``."""
    cfg = copy.deepcopy(base)
    for dotted, value in overrides.items():
        *parents, leaf = dotted.split(".")
        node = cfg
        for key in parents:
            node = node[key]
        node[leaf] = value
    return cfg


def policy_checkpoint(path: Path, learner: str = "ppo", *, seed: int = 0, weight_scale: float = 1.0,
                      overrides: dict | None = None, **env) -> Path:
    """A checkpoint of ``learner``'s actor as its recipe builds it (``vbc_trl/recipes/config/<learner>.yaml``
    with the ``env.<key>`` overrides ``env`` and the dotted-key ``overrides``), seeded ``seed``, its last layer's weights
    drawn from ``N(0, weight_scale / sqrt(fan_in))`` so that the action depends on the state
    (the recipes start it near 0), saved with ``save_checkpoint``."""
    import torch

    from vbc_trl.rl.actors import mean_network
    from vbc_trl.rl.checkpoint import save_checkpoint
    from vbc_trl.rl.learners import make_models

    cfg = with_overrides(recipe_config(learner), **{f"env.{k}": v for k, v in env.items()}, **(overrides or {}))
    torch.manual_seed(seed)
    models = make_models(cfg, learner)
    last = mean_network(models.actor)[-1]
    with torch.no_grad():
        last.weight.normal_(0.0, weight_scale / last.weight.shape[1] ** 0.5)
    return save_checkpoint(path, actor=models.actor, optimizer=None, scheduler=None,
                           progress={"epoch": 0, "frames": 0}, config=cfg, env=models.meta,
                           metrics={})
