"""Image features of the ceiling markers: centroids in pixels, depth in metres, which were
found; and the analytic path that measures them by projecting the known marker centres through
the pinhole model (the fast path for training). The rendered path, OpenCV contours on a
PyBullet image, is ``vbc_trl.sim.extraction``; both lose a marker at the same place, once its
disc would touch the image border.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import CameraIntrinsics


@dataclass
class Features:
    """Features of N markers (leading batch dimensions allowed): ``s (..., N, 2)`` pixels,
    ``depth (..., N)`` metres and ``found (..., N)``; lost markers hold NaN."""

    s: np.ndarray
    depth: np.ndarray
    found: np.ndarray

    @property
    def all_found(self) -> np.ndarray:
        return self.found.all(axis=-1)


class AnalyticProjector:
    """Pinhole projection of known marker centres, with the extractor's loss rule: a marker is
    lost when its image disc (radius ``marker_radius_m`` seen at the point's depth) touches
    the image border, or when it lies behind the camera."""

    def __init__(self, camera: CameraIntrinsics, *, marker_radius_m: float) -> None:
        self.camera = camera
        self.marker_radius_m = float(marker_radius_m)

    def project(self, points_camera: np.ndarray) -> Features:
        """Features of camera-frame marker centres ``(..., N, 3)``."""
        points = np.asarray(points_camera, dtype=np.float64)
        depth = points[..., 2]
        ahead = depth > 0
        safe = np.where(ahead, depth, 1.0)
        s = self.camera.project_xyz(points[..., 0], points[..., 1], safe)
        radius_px = self.marker_radius_m * self.camera.fx / safe
        found = self.camera.contains(s, margin=radius_px + 1.0) & ahead
        if found.all():
            return Features(s, depth.copy(), found)
        s = np.where(found[..., None], s, np.nan)
        depth = np.where(found, depth, np.nan)
        return Features(s, depth, found)
