"""Objects several test modules build: a valid ``EpisodeRecord`` with fields to override,
and a recipe's default config with dotted-key overrides."""

import copy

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
