"""The servo law of the paper's eq. 3, in ViSP's vocabulary: image features ``s`` (N points),
desired features ``s_star``, error ``e = s - s_star``, interaction matrix ``L``
(``vbc_trl.control.interaction``), the Jacobian mix ``x`` between the current matrix
(CURRENT, ``x = 1``, C-JM) and the desired one (DESIRED, ``x = 0``, D-JM), and the gain
``lambda`` (the paper's phi)::

    e1 = pinv(x L(s) + (1 - x) L(s_star)) e,    v = -lambda e1

``x = 0.5`` is ViSP's MEAN (A-JM): one pseudo-inverse of the averaged matrix. Two forms:
the planar robot's, in pixels with the 2x3 matrix of eq. 6 (``servo_direction``), and the
free camera's, in normalised coordinates with ViSP's 2x6 point matrix
(``point_servo_direction``). ``DIRECTIONS`` names each motion model's. Pure numpy; leading
batch dimensions are allowed.
"""

from __future__ import annotations

import numpy as np

from ..sim.camera import CameraIntrinsics
from ..sim.reductions import axis_max, axis_min
from .interaction import interaction_matrix, point_interaction_matrix


def check_mix(x) -> np.ndarray:
    """Validate the Jacobian mix ``x``: finite and inside ``[0, 1]``."""
    x = np.asarray(x, dtype=np.float64)
    if not ((x >= 0.0) & (x <= 1.0)).all():  # NaN fails both
        raise ValueError(f"x={x.tolist()!r} is not allowed: the Jacobian mix must lie in [0, 1]")
    return x


def check_gain(gain) -> np.ndarray:
    """Validate the servo gain: finite and ``>= 0``."""
    gain = np.asarray(gain, dtype=np.float64)
    if not ((gain >= 0.0) & (gain < np.inf)).all():  # NaN fails both
        raise ValueError(f"gain={gain.tolist()!r} is not allowed: the servo gain must be >= 0")
    return gain


def mixed_interaction_matrix(L: np.ndarray, L_star: np.ndarray, x) -> np.ndarray:
    """``x L + (1 - x) L_star`` for a mix ``x`` in ``[0, 1]`` (scalar or per batch element)."""
    x = check_mix(x)[..., None, None]
    return x * L + (1.0 - x) * L_star


def desired_points(points_star: np.ndarray, z_star, shape: tuple) -> np.ndarray:
    """The desired points to build ``L(s_star)`` from: as given when their depths ``z_star``
    are the same for every batch element (at most one per point), so that the matrix is built
    once and broadcast in the mix; else broadcast to the current points' ``shape``."""
    if np.ndim(z_star) > points_star.ndim - 1:
        return np.broadcast_to(points_star, shape)
    return points_star


def servo_direction(s, s_star, depth, camera: CameraIntrinsics, x, depth_star=None) -> np.ndarray:
    """``e1 = pinv(x L(s) + (1 - x) L(s_star)) (s - s_star).ravel()`` of the planar robot, pixel
    features, ``(..., 3)``; ``depth_star`` is the depth used in ``L(s_star)`` (default ``depth``)."""
    s = np.asarray(s, dtype=np.float64)
    z_star = depth if depth_star is None else depth_star
    s_star = desired_points(np.asarray(s_star, dtype=np.float64), z_star, s.shape)
    L = interaction_matrix(s, depth, camera)
    L_star = interaction_matrix(s_star, z_star, camera)
    J = mixed_interaction_matrix(L, L_star, x)
    e = (s - s_star).reshape(*s.shape[:-2], -1, 1)
    return least_squares(J, e)[..., 0]


def normalised(s: np.ndarray, camera: CameraIntrinsics) -> np.ndarray:
    """Pixel points ``(..., 2)`` in normalised coordinates ``((u - cx) / fx, (v - cy) / fy)``."""
    s = np.asarray(s, dtype=np.float64)
    return np.stack(((s[..., 0] - camera.cx) / camera.fx, (s[..., 1] - camera.cy) / camera.fy), -1)


def point_servo_direction(s, s_star, depth, camera: CameraIntrinsics, x, depth_star=None) -> np.ndarray:
    """``e1`` of a free camera, ``(..., 6)``: the pixel features are taken to normalised
    coordinates, where ``e`` and ViSP's point matrix live."""
    xy = normalised(s, camera)
    z_star = depth if depth_star is None else depth_star
    xy_star = desired_points(normalised(s_star, camera), z_star, xy.shape)
    L = point_interaction_matrix(xy, depth)
    L_star = point_interaction_matrix(xy_star, z_star)
    J = mixed_interaction_matrix(L, L_star, x)
    e = (xy - xy_star).reshape(*xy.shape[:-2], -1, 1)
    return least_squares(J, e)[..., 0]


def least_squares(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``pinv(J) @ e`` for stacks of tall matrices. Where ``J`` has full column rank and is
    well conditioned (the Cholesky factor of ``J^T J`` exists and its diagonal spans less
    than six decades), by the normal equations: the same vector, a batched 6x6 solve instead
    of an SVD each. Elsewhere by the pseudo-inverse."""
    JT = np.swapaxes(J, -1, -2)
    A, b = JT @ J, JT @ e
    try:
        diagonal = np.diagonal(np.linalg.cholesky(A), axis1=-2, axis2=-1)
    except np.linalg.LinAlgError:  # some matrix of the stack is singular
        return np.linalg.pinv(J) @ e
    out = np.linalg.solve(A, b)
    bad = axis_min(diagonal) < 1e-6 * axis_max(diagonal)
    if np.any(bad):
        out[bad] = np.linalg.pinv(J[bad]) @ e[bad]
    return out


#: The servo direction of each motion model.
DIRECTIONS = {"kinematic": servo_direction, "pybullet": servo_direction,
              "free_camera": point_servo_direction}


def control_law(
    s: np.ndarray,
    s_star: np.ndarray,
    depth,
    camera: CameraIntrinsics,
    x,
    gain,
    depth_star=None,
) -> np.ndarray:
    """Body twist ``(vx, vy, wz)`` of the paper's eq. 3:
    ``-gain * pinv(x L(s) + (1 - x) L(s_star)) @ (s - s_star).ravel()``.

    ``depth_star`` is the depth used in ``L(s_star)``; it defaults to ``depth``. Leading batch
    dimensions are allowed, with ``x`` and ``gain`` scalars or one per batch element.
    """
    gain = check_gain(gain)
    return -gain[..., None] * servo_direction(s, s_star, depth, camera, x, depth_star)
