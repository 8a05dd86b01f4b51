"""Motion models: how a batch of robots moves under the body twists it executes during one
control period.

Each model keeps nothing but what it needs to move the robots; the simulator owns the poses.

* ``KinematicMotion``: the vectorised numpy twin of the PyBullet base's integration, the body
  twist re-expressed in the world frame at each substep (explicit Euler). No PyBullet.
* ``PyBulletMotion``: one ``PyBulletScene`` per robot under velocity-controlled joints; the
  scenes also render the rendered features.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def integrate_twist(pose: np.ndarray, twist: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """The kinematic twin of ``PyBulletScene.apply_twist``: the body twist re-expressed in the
    world frame at each substep, explicit Euler, for poses ``(B, 3)``."""
    pose = pose.copy()
    h = dt / substeps
    for _ in range(substeps):
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        pose[:, 0] += (c * twist[:, 0] - s * twist[:, 1]) * h
        pose[:, 1] += (s * twist[:, 0] + c * twist[:, 1]) * h
        pose[:, 2] += twist[:, 2] * h
    return pose


class KinematicMotion:
    """Planar holonomic bases integrated in numpy (``integrate_twist``)."""

    def __init__(self, control_period: float, substeps: int) -> None:
        self.control_period = float(control_period)
        self.substeps = int(substeps)

    def place(self, robots: np.ndarray, poses: np.ndarray) -> None:
        """Put robots ``robots`` at rest at ``poses`` ``(len(robots), 3)``: nothing to do."""

    def advance(self, poses: np.ndarray, twists: np.ndarray) -> np.ndarray:
        """The poses ``(B, 3)`` one control period after ``poses`` under ``twists``."""
        return integrate_twist(poses, twists, self.control_period, self.substeps)

    def close(self) -> None:
        pass


class PyBulletMotion:
    """Planar holonomic bases, one PyBullet scene each (``PyBulletScene.apply_twist``)."""

    def __init__(self, scenes: Sequence) -> None:
        self.scenes = list(scenes)

    def place(self, robots: np.ndarray, poses: np.ndarray) -> None:
        for r, pose in zip(robots, poses, strict=True):
            self.scenes[r].reset(pose)

    def advance(self, poses: np.ndarray, twists: np.ndarray) -> np.ndarray:
        out = np.empty_like(poses)
        for r, scene in enumerate(self.scenes):
            out[r] = scene.apply_twist(twists[r])
        return out

    def close(self) -> None:
        for scene in self.scenes:
            scene.close()
        self.scenes = []
