"""The free-flying camera of the standard IBVS benchmark (ViSP's ``vpSimulatorCamera``): a
camera that executes any twist ``(vx, vy, vz, wx, wy, wz)`` in its own frame, in front of a
target of points fixed in the world.

Frames follow ViSP: the camera's z axis is its optical axis, x points right and y down in
the image. The world frame is the target's (object) frame, so a camera pose ``wMc`` is also
``oMc``, the inverse of ViSP's ``cMo``. A pose vector is ``(tx, ty, tz, tux, tuy, tuz)`` of
``wMc`` (``vbc_trl.sim.se3``). Each period the pose moves by the SE(3) exponential map of the
executed twist, ``wMc <- wMc exp(v dt)``, as ``vpSimulatorCamera::setVelocity`` does; the
state is kept as matrices, so no pose vector is converted back (and ``state_dict`` gives them
as they are).
"""

from __future__ import annotations

import numpy as np

from .se3 import exp_twist, homogeneous, inverse, pose_vector
from .state import ArraysState


def saturate_whole(v: np.ndarray, linear: float, angular: float) -> np.ndarray:
    """ViSP's ``vpRobot::saturateVelocities``: when a component exceeds its limit, the whole
    twist is scaled down by the largest excess, so its direction is kept."""
    v = np.asarray(v, dtype=np.float64)
    limits = np.array([linear] * 3 + [angular] * 3)
    excess = np.max(np.abs(v) / limits, axis=-1, keepdims=True)
    return v / np.maximum(excess, 1.0)


def points_in_camera(wMc: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points ``(N, 3)`` in the frames of cameras at ``wMc`` ``(..., 4, 4)``: ``(..., N, 3)``."""
    cMw = inverse(wMc)
    return np.einsum("...ij,nj->...ni", cMw[..., :3, :3], points) + cMw[..., None, :3, 3]


class FreeCameraMotion(ArraysState):
    """B free-flying cameras before the world points ``points`` ``(N, 3)``; the poses ``wMc``
    are the state."""

    state_arrays = ("wMc",)

    pose_dim = 6
    twist_dim = 6
    linear_axes = np.array([True, True, True, False, False, False])

    def __init__(self, batch_size: int, control_period: float, points: np.ndarray) -> None:
        self.control_period = float(control_period)
        self.points = np.asarray(points, dtype=np.float64)
        self.wMc = np.tile(np.eye(4), (batch_size, 1, 1))

    def points_at(self, poses: np.ndarray) -> np.ndarray:
        """The target's points ``(..., N, 3)`` in the frames of cameras at pose vectors."""
        return points_in_camera(homogeneous(poses), self.points)

    @staticmethod
    def saturate(v: np.ndarray, linear: float, angular: float) -> np.ndarray:
        return saturate_whole(v, linear, angular)

    def place(self, robots: np.ndarray, poses: np.ndarray) -> None:
        self.wMc[robots] = homogeneous(poses)

    def advance(self, twists: np.ndarray) -> np.ndarray:
        self.wMc = self.wMc @ exp_twist(twists, self.control_period)
        return pose_vector(self.wMc)

    def camera_points(self, robots) -> np.ndarray:
        return points_in_camera(self.wMc[robots], self.points)

    def close(self) -> None:
        pass
