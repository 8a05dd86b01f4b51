"""Scenarios: the target, the goal pose and the distribution of start poses, read from
a YAML file (a name for one shipped in ``envs/``, or a path) into typed,
validated objects, with the simulator settings the scenario needs (its ``sim:`` block,
``SimConfig`` fields).

Two kinds, by the file's ``motion``:

* ``planar`` (the default): a holonomic base under a ceiling target of four markers
  (``Scenario``); poses are ``(x m, y m, yaw rad)``, the files give yaw in degrees.
* ``free_camera``: a free-flying camera before a target of points (``CameraScenario``, the
  standard IBVS benchmark); the files give ViSP's ``cMo`` (the target's pose in the camera
  frame, translation in metres and theta-u in degrees), the objects hold camera poses
  ``wMc`` in the target's frame as pose vectors (``vbc_trl.sim.se3``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..store.options import ENVS_DIR, SCENARIO_KINDS, scenario_names
from .se3 import homogeneous, inverse, pose_vector
from .target import TargetGeometry, square_target


@dataclass(frozen=True)
class Scenario:
    """A planar base under the ceiling target; starts uniform in a box of poses."""

    name: str
    goal: np.ndarray  # (3,)
    start_low: np.ndarray  # (3,)
    start_high: np.ndarray  # (3,)
    target: TargetGeometry
    sim_defaults: dict = field(default_factory=dict)
    kind = "planar"

    @property
    def num_markers(self) -> int:
        return self.target.num_markers

    @property
    def marker_radius(self) -> float:
        return self.target.marker_radius

    @property
    def fixed_start(self) -> bool:
        return bool(np.all(self.start_low == self.start_high))

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """One start pose; the same every time for a fixed-start scenario."""
        if self.fixed_start:
            return self.start_low.copy()
        return rng.uniform(self.start_low, self.start_high)


@dataclass(frozen=True)
class CameraScenario:
    """A free camera before a target of points; starts are the nominal start moved by a
    random translation up to ``start_translation`` (m, uniform in the ball) and a rotation
    up to ``start_rotation`` (rad, uniform angle about a uniform axis), both in the camera
    frame. Poses are ``wMc`` pose vectors in the target's frame."""

    name: str
    points: np.ndarray  # (N, 3) target points, m, in the target's frame
    marker_radius: float  # m, the discs drawn at the points when rendered
    goal: np.ndarray  # (6,)
    start: np.ndarray  # (6,) the nominal start
    start_translation: float = 0.0
    start_rotation: float = 0.0
    sim_defaults: dict = field(default_factory=dict)
    kind = "free_camera"

    @property
    def num_markers(self) -> int:
        return int(self.points.shape[0])

    @property
    def fixed_start(self) -> bool:
        return self.start_translation == 0.0 and self.start_rotation == 0.0

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """One start pose; the nominal one every time for a fixed-start scenario."""
        if self.fixed_start:
            return self.start.copy()
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        radius = self.start_translation * rng.uniform() ** (1.0 / 3.0)
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, self.start_rotation)
        move = homogeneous(np.concatenate([radius * direction, angle * axis]))
        return pose_vector(homogeneous(self.start) @ move)


def _camera_pose(spec: dict, where: str) -> np.ndarray:
    """The ``wMc`` pose vector of a file's ``cMo`` (``translation_m``, ``thetau_deg``)."""
    values = []
    for key in ("translation_m", "thetau_deg"):
        value = spec.get(key) if isinstance(spec, dict) else None
        if value is None or np.shape(value) != (3,) or not np.all(np.isfinite(value)):
            raise ValueError(f"{where}.{key}={value!r} is not allowed: three numbers")
        values.append(np.asarray(value, dtype=np.float64) * (math.pi / 180.0 if key == "thetau_deg" else 1.0))
    return pose_vector(inverse(homogeneous(np.concatenate(values))))


def _camera_scenario(spec: dict, name: str, sim_defaults: dict) -> CameraScenario:
    t = spec["target"]
    points = np.asarray(t.get("points_m"), dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 or not np.all(np.isfinite(points)):
        raise ValueError(f"target.points_m={t.get('points_m')!r} is not allowed: four or more [x, y, z] points")
    start = spec["start"]
    spread_t = float(start.get("translation_spread_m", 0.0))
    spread_r = math.radians(float(start.get("rotation_spread_deg", 0.0)))
    if not (spread_t >= 0 and spread_r >= 0):
        raise ValueError("start.translation_spread_m and start.rotation_spread_deg must be >= 0")
    return CameraScenario(name, points, float(t["marker_radius_m"]), _camera_pose(spec["goal"], "goal"),
                          _camera_pose(start, "start"), spread_t, spread_r, sim_defaults)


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


def load_scenario(name_or_path: str | Path) -> Scenario | CameraScenario:
    """A scenario by name (``paper``, ``random``, ...) or by the path of its YAML file; read
    once per file version."""
    path = Path(name_or_path)
    if path.suffix != ".yaml":
        path = ENVS_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ValueError(
            f"scenario {str(name_or_path)!r} is not known: choose one of "
            f"{', '.join(scenario_names())} or give a .yaml path"
        )
    return _read(str(path.resolve()), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _read(path_text: str, mtime_ns: int) -> Scenario | CameraScenario:
    path = Path(path_text)
    spec = yaml.safe_load(path.read_text())
    name = str(spec.get("name", path.stem))
    kind = spec.get("motion", "planar")
    if kind not in SCENARIO_KINDS:
        raise ValueError(f"motion={kind!r} in {path.name} is not allowed: choose one of "
                         f"{', '.join(SCENARIO_KINDS)}")
    sim_defaults = dict(spec.get("sim") or {})
    if kind == "free_camera":
        return _camera_scenario(spec, name, sim_defaults)
    goal, goal_high = _pose_range(spec["goal"], "goal")
    if np.any(goal != goal_high):
        raise ValueError(f"goal in {path.name} must be a single pose, not a range")
    start_low, start_high = _pose_range(spec["start"], "start")
    t = spec["target"]
    target = square_target(
        t["centre_xy_m"], float(t["side_m"]), float(t["marker_radius_m"]), float(t["ceiling_height_m"])
    )
    return Scenario(name, goal, start_low, start_high, target, sim_defaults)
