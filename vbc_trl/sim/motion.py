"""Motion models: how a batch of robots (or cameras) moves under the twists it executes during
one control period, and where the target's points lie in each camera's frame.

Every model keeps its own state and has the same small interface: ``pose_dim`` and
``twist_dim``; ``place(robots, poses)`` puts robots at rest at pose vectors; ``advance(twists)``
moves every robot for one period and returns the new pose vectors; ``camera_points(robots)``
gives the target's points in those robots' camera frames; ``saturate(twists, linear, angular)``
applies the speed limits the way that platform does. The numpy models also keep their state
as arrays (``state_spec``, ``state_dict``, ``load_state_dict``; ``vbc_trl.sim.state``); a
PyBullet scene has none to give.

* ``KinematicMotion``: planar holonomic bases, ``(x, y, yaw)``, the vectorised numpy twin of
  the PyBullet base's integration (the body twist re-expressed in the world frame at each
  substep, explicit Euler). No PyBullet.
* ``PyBulletMotion``: the same bases, one ``PyBulletScene`` per robot under velocity-controlled
  joints; the scenes also render the rendered features.
* ``FreeCameraMotion``: free-flying cameras (``vbc_trl.sim.free_camera``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .state import ArraysState
from .target import TargetGeometry, camera_frame_points


def integrate_twist(pose: np.ndarray, twist: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """The kinematic twin of ``PyBulletScene.apply_twist``: the body twist re-expressed in the
    world frame at each substep, explicit Euler, for poses ``(B, 3)``."""
    h = dt / substeps
    x, y, yaw = (pose[:, k].copy() for k in range(3))
    vx, vy = twist[:, 0], twist[:, 1]
    turn = twist[:, 2] * h  # the same every substep
    for _ in range(substeps):
        c, s = np.cos(yaw), np.sin(yaw)
        x += (c * vx - s * vy) * h
        y += (s * vx + c * vy) * h
        yaw += turn
    return np.stack((x, y, yaw), axis=-1)


def saturate_planar(v: np.ndarray, linear: float, angular: float) -> np.ndarray:
    """A planar base's speed limits: ``(vx, vy)`` scaled together to at most ``linear`` (the
    direction kept), ``wz`` clipped to ``angular``."""
    v = np.asarray(v, dtype=np.float64).copy()
    speed = np.hypot(v[:, 0], v[:, 1])
    scale = np.minimum(1.0, linear / np.maximum(speed, 1e-300))
    v[:, 0] *= scale
    v[:, 1] *= scale
    v[:, 2] = np.clip(v[:, 2], -angular, angular)
    return v


class _PlanarBase:
    """What the planar models share: the pose and twist layout, the limits, and the camera
    frame of a base under the ceiling target."""

    pose_dim = 3
    twist_dim = 3
    #: per twist component: a linear (True) or an angular (False) speed
    linear_axes = np.array([True, True, False])

    def __init__(self, target: TargetGeometry, camera_height: float) -> None:
        self.target = target
        self.camera_height = float(camera_height)

    def points_at(self, poses: np.ndarray) -> np.ndarray:
        """The target's points ``(..., N, 3)`` in the camera frames of pose vectors ``(..., 3)``."""
        return camera_frame_points(poses, self.target, self.camera_height)

    @staticmethod
    def saturate(v: np.ndarray, linear: float, angular: float) -> np.ndarray:
        return saturate_planar(v, linear, angular)


class KinematicMotion(_PlanarBase, ArraysState):
    """Planar holonomic bases integrated in numpy (``integrate_twist``); the poses are the state."""

    state_arrays = ("pose",)

    def __init__(self, batch_size: int, control_period: float, substeps: int,
                 target: TargetGeometry, camera_height: float) -> None:
        super().__init__(target, camera_height)
        self.control_period = float(control_period)
        self.substeps = int(substeps)
        self.pose = np.zeros((batch_size, 3))

    def place(self, robots: np.ndarray, poses: np.ndarray) -> None:
        self.pose[robots] = poses

    def advance(self, twists: np.ndarray) -> np.ndarray:
        self.pose = integrate_twist(self.pose, twists, self.control_period, self.substeps)
        return self.pose.copy()

    def camera_points(self, robots) -> np.ndarray:
        return self.points_at(self.pose[robots])

    def close(self) -> None:
        pass


class PyBulletMotion(_PlanarBase):
    """Planar holonomic bases, one PyBullet scene each (``PyBulletScene.apply_twist``)."""

    def __init__(self, scenes: Sequence, target: TargetGeometry, camera_height: float) -> None:
        super().__init__(target, camera_height)
        self.scenes = list(scenes)
        self.pose = np.zeros((len(self.scenes), 3))

    def place(self, robots: np.ndarray, poses: np.ndarray) -> None:
        for r, pose in zip(robots, poses, strict=True):
            self.scenes[r].reset(pose)
            self.pose[r] = pose

    def advance(self, twists: np.ndarray) -> np.ndarray:
        for r, scene in enumerate(self.scenes):
            self.pose[r] = scene.apply_twist(twists[r])
        return self.pose.copy()

    def camera_points(self, robots) -> np.ndarray:
        return self.points_at(self.pose[robots])

    def close(self) -> None:
        for scene in self.scenes:
            scene.close()
        self.scenes = []
