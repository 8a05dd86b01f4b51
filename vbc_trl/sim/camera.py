"""The camera: pinhole intrinsics in pixels, and the camera PyBullet renders (field of view,
image size, clipping planes) from which they derive. Pure numpy: the analytic feature path
needs no renderer.

Pixel convention (``docs/geometry.md``): the centre of pixel ``(row i, column j)`` is at
``(u, v) = (j, i)``, so the image spans ``-0.5 .. W - 0.5`` in ``u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_IMAGE_SIZE = 32


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; ``(cx, cy)`` is the principal point in the index
    convention of the image arrays (the centre of pixel ``(0, 0)`` is at ``(0, 0)``)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value < MIN_IMAGE_SIZE:
                raise ValueError(
                    f"camera {name}={value!r} is not allowed: must be an integer >= {MIN_IMAGE_SIZE} px"
                )
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"camera {name}={value!r} is not allowed: must be > 0")

    @property
    def diagonal(self) -> float:
        """Image diagonal in pixels, the normaliser of the paper's eq. 17."""
        return float(np.hypot(self.width, self.height))

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` of camera-frame points ``(..., 3)``."""
        p = np.asarray(points_camera, dtype=np.float64)
        return self.project_xyz(p[..., 0], p[..., 1], p[..., 2])

    def project_xyz(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """``project`` of the points' coordinates given apart, each ``(...)``: ``(..., 2)``."""
        out = np.empty((*np.shape(z), 2))
        np.add(self.fx * x / z, self.cx, out=out[..., 0])
        np.add(self.fy * y / z, self.cy, out=out[..., 1])
        return out

    def contains(self, s: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether pixel points ``(..., 2)`` lie inside the image, ``margin`` px from the border."""
        s = np.asarray(s, dtype=np.float64)
        u, v = s[..., 0], s[..., 1]
        return (
            (u >= -0.5 + margin)
            & (u <= self.width - 0.5 - margin)
            & (v >= -0.5 + margin)
            & (v <= self.height - 0.5 - margin)
        )


@dataclass(frozen=True)
class CameraModel:
    """An ideal pinhole camera as PyBullet renders it: vertical field of view, image size and
    clipping planes. The principal point follows the tiny renderer's pixel convention, measured
    in ``docs/geometry.md`` (the scene tests re-measure it): ``cx = W / 2`` and
    ``cy = H / 2 - 1`` in index units, half a pixel off the naive ``(W - 1) / 2`` on each axis
    (0.7 px in all)."""

    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    near: float = 0.05
    far: float = 5.0

    def projection_matrix(self) -> list[float]:
        """The column-major OpenGL projection matrix of PyBullet's
        ``computeProjectionMatrixFOV``, float for float: Bullet computes the scales in double
        and stores every entry as a C float."""
        f32 = np.float32
        y_scale = f32(1.0 / math.tan(math.pi / 180.0 * f32(self.fov_deg) / 2))
        x_scale = f32(y_scale / f32(self.width / self.height))
        near, far = f32(self.near), f32(self.far)
        m = np.zeros(16, dtype=np.float32)
        m[0], m[5], m[11] = x_scale, y_scale, -1.0
        m[10] = (near + far) / (near - far)
        m[14] = f32(2) * far * near / (near - far)
        return [float(v) for v in m]

    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics derived from the projection matrix (column-major 4x4)."""
        P = np.asarray(self.projection_matrix(), dtype=np.float64).reshape(4, 4).T
        fx = P[0, 0] * self.width / 2.0
        fy = P[1, 1] * self.height / 2.0
        cx = self.width / 2.0
        cy = self.height / 2.0 - 1.0
        return CameraIntrinsics(self.width, self.height, fx, fy, cx, cy)

    def depth_from_buffer(self, buffer: np.ndarray) -> np.ndarray:
        """Metric depth along the optical axis from the non-linear OpenGL depth buffer."""
        d = np.asarray(buffer, dtype=np.float64)
        return self.far * self.near / (self.far - (self.far - self.near) * d)
