"""Interaction matrices: how image features move under the camera's twist, ``ds/dt = L v``.

The planar robot (``docs/geometry.md``): the camera sits on the robot's yaw axis, its optical
axis points straight up at a planar ceiling target, and its frame is the robot frame
(x_c = robot forward, y_c = robot left, z_c = up). A ceiling point at robot-frame position
``(X, Y)`` and height ``Z`` above the camera projects to ``u = fx X / Z + cx``,
``v = fy Y / Z + cy``. Under a body twist ``(vx, vy, wz)`` the point moves in the robot frame
as ``dX = -vx + wz Y``, ``dY = -vy - wz X``, which gives the rows of the paper's eq. 6::

    du = -fx/Z vx + 0 vy + (fx/fy) (v - cy) wz
    dv = 0 vx - fy/Z vy - (fy/fx) (u - cx) wz

All functions are pure numpy and accept leading batch dimensions.
"""

from __future__ import annotations

import numpy as np

from ..sim.camera import CameraIntrinsics


def _points_and_depths(name: str, points, depth, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``points`` ``(..., N, 2)`` and their depths broadcast to ``(..., N)``, as float64,
    checked: a ``ValueError`` for another shape or a depth that is not finite and positive."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim < 2 or points.shape[-1] != 2:
        raise ValueError(f"{name} has shape {points.shape}: expected (..., N, 2) {what}")
    z = np.asarray(depth, dtype=np.float64)
    if z.shape != points.shape[:-1]:
        z = np.broadcast_to(z, points.shape[:-1])
    if not ((z > 0.0) & (z < np.inf)).all():  # NaN fails both
        raise ValueError("depth must be finite and > 0 for every point")
    return points, z


def interaction_matrix(s: np.ndarray, depth, camera: CameraIntrinsics) -> np.ndarray:
    """Interaction matrix ``L`` of N image points: ``ds/dt = L @ (vx, vy, wz)``.

    ``s`` is ``(..., N, 2)`` in pixels, ``depth`` the points' depths ``Z`` in metres (a scalar,
    ``(..., N)`` or broadcastable). Returns ``(..., 2N, 3)`` with rows ordered
    ``u_1, v_1, u_2, v_2, ...`` to match ``(s - s_star).ravel()``.
    """
    s, z = _points_and_depths("s", s, depth, "pixel points")
    L = np.zeros((*s.shape[:-1], 2, 3))  # (..., N, 2, 3): rows du, dv of each point
    L[..., 0, 0] = -camera.fx / z
    L[..., 0, 2] = (camera.fx / camera.fy) * (s[..., 1] - camera.cy)
    L[..., 1, 1] = -camera.fy / z
    L[..., 1, 2] = -(camera.fy / camera.fx) * (s[..., 0] - camera.cx)
    return L.reshape(*s.shape[:-2], 2 * s.shape[-2], 3)


def point_interaction_matrix(xy: np.ndarray, depth) -> np.ndarray:
    """The interaction matrix of N image points in normalised coordinates (ViSP's
    ``vpFeaturePoint``): ``d(x, y)/dt = L @ (vx, vy, vz, wx, wy, wz)`` for a camera twist in
    the camera frame (z the optical axis)::

        Lx = [-1/Z,    0, x/Z,     x y, -(1 + x^2),  y]
        Ly = [   0, -1/Z, y/Z, 1 + y^2,       -x y, -x]

    ``xy`` is ``(..., N, 2)``, ``depth`` the points' ``Z`` (m, broadcastable to ``(..., N)``).
    Returns ``(..., 2N, 6)``, rows ``x_1, y_1, x_2, ...``. The planar matrix above is
    ``diag(fx, fy)`` times its columns ``vx, vy, wz``.
    """
    xy, z = _points_and_depths("xy", xy, depth, "normalised points")
    x, y = xy[..., 0], xy[..., 1]
    zero = np.zeros_like(x)
    row_x = np.stack((-1.0 / z, zero, x / z, x * y, -(1.0 + x * x), y), axis=-1)
    row_y = np.stack((zero, -1.0 / z, y / z, 1.0 + y * y, -x * y, -x), axis=-1)
    L = np.stack((row_x, row_y), axis=-2)  # (..., N, 2, 6)
    return L.reshape(*xy.shape[:-2], 2 * xy.shape[-2], 6)
