"""Scenarios: the ceiling target, the goal pose and the distribution of start poses, read from
``envs/<name>.yaml`` into typed, validated objects. Poses are ``(x m, y m, yaw rad)``; the
YAML files use degrees for yaw."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..options import SCENARIO_DIR, scenario_names
from .target import TargetGeometry, square_target


@dataclass(frozen=True)
class Scenario:
    name: str
    goal: np.ndarray  # (3,)
    start_low: np.ndarray  # (3,)
    start_high: np.ndarray  # (3,)
    target: TargetGeometry

    @property
    def fixed_start(self) -> bool:
        return bool(np.all(self.start_low == self.start_high))

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """One start pose; the same every time for a fixed-start scenario."""
        if self.fixed_start:
            return self.start_low.copy()
        return rng.uniform(self.start_low, self.start_high)


def _pose_range(spec: dict, where: str) -> tuple[np.ndarray, np.ndarray]:
    low, high = [], []
    for key in ("x_m", "y_m", "yaw_deg"):
        if key not in spec:
            raise ValueError(f"{where}.{key} is missing: a pose needs x_m, y_m and yaw_deg")
        value = spec[key]
        lo, hi = (value, value) if np.isscalar(value) else value
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"{where}.{key}={value!r} is not allowed: a number or [low, high]")
        scale = math.pi / 180.0 if key == "yaw_deg" else 1.0
        low.append(float(lo) * scale)
        high.append(float(hi) * scale)
    return np.array(low), np.array(high)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by name (``paper``, ``random``, ...) or by the path of its YAML file."""
    path = Path(name_or_path)
    if path.suffix != ".yaml":
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ValueError(
            f"scenario {str(name_or_path)!r} is not known: choose one of "
            f"{', '.join(scenario_names())} or give a .yaml path"
        )
    spec = yaml.safe_load(path.read_text())
    goal, goal_high = _pose_range(spec["goal"], "goal")
    if np.any(goal != goal_high):
        raise ValueError(f"goal in {path.name} must be a single pose, not a range")
    start_low, start_high = _pose_range(spec["start"], "start")
    t = spec["target"]
    target = square_target(
        t["centre_xy_m"], float(t["side_m"]), float(t["marker_radius_m"]), float(t["ceiling_height_m"])
    )
    return Scenario(str(spec.get("name", path.stem)), goal, start_low, start_high, target)
