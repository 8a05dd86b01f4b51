"""Rigid motions in ViSP's conventions, vectorised over leading batch dimensions.

* ``rotation_from_thetau``: the rotation of a theta-u vector (``vpRotationMatrix(vpThetaUVector)``,
  Rodrigues with an unnormalised axis);
* ``thetau_from_rotation``: its inverse (``vpThetaUVector(vpRotationMatrix)``);
* ``homogeneous`` / ``pose_vector``: 4x4 matrices from and to ``(tx, ty, tz, tux, tuy, tuz)``;
* ``inverse``: the inverse of a rigid transform;
* ``exp_twist``: ``vpExponentialMap::direct(v, dt)``, the displacement of a body moving with
  the constant twist ``v = (vx, vy, vz, wx, wy, wz)`` (expressed in its own frame) for ``dt``.

The small-angle limits use ViSP's thresholds (``vpMath::sinc`` and ``mcosc``), so the
integration is ViSP's to the last bits.
"""

from __future__ import annotations

import numpy as np

#: ``vpMath``'s thresholds under which the ratios take their limits.
SINC_EPS = 1e-8
MCOSC_EPS = 2.5e-4


def _sinc(theta):
    """``sin(theta) / theta``, 1 near 0."""
    small = np.abs(theta) < SINC_EPS
    safe = np.where(small, 1.0, theta)
    return np.where(small, 1.0, np.sin(safe) / safe)


def _mcosc(theta):
    """``(1 - cos(theta)) / theta^2``, 1/2 near 0."""
    small = np.abs(theta) < MCOSC_EPS
    safe = np.where(small, 1.0, theta)
    return np.where(small, 0.5, (1.0 - np.cos(safe)) / safe / safe)


def _msinc(theta):
    """``(1 - sin(theta) / theta) / theta^2``, 1/6 near 0."""
    small = np.abs(theta) < MCOSC_EPS
    safe = np.where(small, 1.0, theta)
    return np.where(small, 1.0 / 6.0, (1.0 - np.sin(safe) / safe) / safe / safe)


def skew(u: np.ndarray) -> np.ndarray:
    """``[u]x`` for vectors ``(..., 3)``: ``skew(u) @ w == cross(u, w)``."""
    u = np.asarray(u, dtype=np.float64)
    z = np.zeros(u.shape[:-1])
    return np.stack([
        np.stack([z, -u[..., 2], u[..., 1]], -1),
        np.stack([u[..., 2], z, -u[..., 0]], -1),
        np.stack([-u[..., 1], u[..., 0], z], -1),
    ], -2)


def rotation_from_thetau(u: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` of theta-u vectors ``(..., 3)``:
    ``cos(t) I + sinc(t) [u]x + mcosc(t) u u^T``, ``t = |u|``."""
    u = np.asarray(u, dtype=np.float64)
    theta = np.linalg.norm(u, axis=-1)[..., None, None]
    outer = u[..., :, None] * u[..., None, :]
    return np.cos(theta) * np.eye(3) + _sinc(theta) * skew(u) + _mcosc(theta) * outer


def thetau_from_rotation(R: np.ndarray) -> np.ndarray:
    """Theta-u vectors ``(..., 3)`` of rotations ``(..., 3, 3)``, angles in ``[0, pi]``. The
    angle is ``atan2(sin, cos)`` of the antisymmetric and symmetric parts (accurate near 0 and
    pi); near pi, where the antisymmetric part vanishes, the axis comes from the symmetric
    part, ``(R + R^T) / 2 = cos I + (1 - cos) a a^T``, its sign from the antisymmetric one."""
    R = np.asarray(R, dtype=np.float64)
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1]], -1) / 2.0  # sin(theta) * axis
    sin = np.linalg.norm(vee, axis=-1)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    theta = np.arctan2(sin, cos)
    general = vee / _sinc(theta)[..., None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # where not near pi
        outer = ((R + np.swapaxes(R, -1, -2)) / 2.0 - cos[..., None, None] * np.eye(3))
        outer = outer / (1.0 - cos)[..., None, None]  # a a^T
        j = np.argmax(np.diagonal(outer, axis1=-2, axis2=-1), axis=-1)[..., None, None]
        column = np.take_along_axis(outer, j, -1)[..., 0]
        axis = column / np.sqrt(np.take_along_axis(column, j[..., 0], -1))
        axis = np.where((axis * vee).sum(-1, keepdims=True) < 0, -axis, axis)
    return np.where((sin < 1e-3)[..., None] & (cos < 0)[..., None], axis * theta[..., None], general)


def homogeneous(pose: np.ndarray) -> np.ndarray:
    """4x4 transforms ``(..., 4, 4)`` of pose vectors ``(..., 6)``: translation, then theta-u
    (``vpHomogeneousMatrix(tx, ty, tz, tux, tuy, tuz)``)."""
    pose = np.asarray(pose, dtype=np.float64)
    M = np.zeros((*pose.shape[:-1], 4, 4))
    M[..., :3, :3] = rotation_from_thetau(pose[..., 3:])
    M[..., :3, 3] = pose[..., :3]
    M[..., 3, 3] = 1.0
    return M


def pose_vector(M: np.ndarray) -> np.ndarray:
    """Pose vectors ``(..., 6)`` of 4x4 transforms: translation, then theta-u."""
    M = np.asarray(M, dtype=np.float64)
    return np.concatenate([M[..., :3, 3], thetau_from_rotation(M[..., :3, :3])], -1)


def inverse(M: np.ndarray) -> np.ndarray:
    """The inverse of rigid transforms ``(..., 4, 4)``: ``(R^T, -R^T t)``."""
    M = np.asarray(M, dtype=np.float64)
    R_t = np.swapaxes(M[..., :3, :3], -1, -2)
    out = np.zeros_like(M)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -(R_t @ M[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def exp_twist(v: np.ndarray, dt: float) -> np.ndarray:
    """``vpExponentialMap::direct``: the displacements ``(..., 4, 4)`` of bodies moving for
    ``dt`` with the constant twists ``v`` ``(..., 6)`` in their own frames. With
    ``u = w dt``: rotation ``exp([u]x)``, translation ``(sinc I + mcosc [u]x + msinc u u^T) v dt``."""
    vdt = np.asarray(v, dtype=np.float64) * dt
    u = vdt[..., 3:]
    theta = np.linalg.norm(u, axis=-1)[..., None, None]
    outer = u[..., :, None] * u[..., None, :]
    V = _sinc(theta) * np.eye(3) + _mcosc(theta) * skew(u) + _msinc(theta) * outer
    D = np.zeros((*vdt.shape[:-1], 4, 4))
    D[..., :3, :3] = rotation_from_thetau(u)
    D[..., :3, 3] = (V @ vdt[..., :3, None])[..., 0]
    D[..., 3, 3] = 1.0
    return D
