"""Whether a start sees the target: every marker disc in front of the camera and a margin
inside the image. The simulator refuses a given start that does not, and the start files'
rows are split on it (``vbc_trl.evaluation.starts``)."""

from __future__ import annotations

import math

import numpy as np

from .camera import CameraIntrinsics


class StartNotVisibleError(ValueError):
    """A start pose from which the target is not fully visible."""


def visible_with_margin(points: np.ndarray, marker_radius: float, camera: CameraIntrinsics,
                        margin_px: float) -> np.ndarray:
    """Whether, for camera-frame target points ``(..., N, 3)``, every marker disc (radius
    ``marker_radius`` m) lies in front of the camera and ``margin_px`` inside the image: a
    start from which all markers are in view."""
    points = np.asarray(points, dtype=np.float64)
    z = points[..., 2]
    ahead = z > 0
    safe = np.where(ahead, z, 1.0)
    s = camera.project(np.concatenate([points[..., :2], safe[..., None]], -1))
    radius_px = marker_radius * camera.fx / safe
    return (ahead & camera.contains(s, margin=radius_px + margin_px)).all(-1)


def describe_start(pose: np.ndarray) -> str:
    """A start pose in words: ``(x, y, yaw)`` of a planar base, or the camera's translation
    and theta-u."""
    if len(pose) == 3:
        x, y, yaw = pose
        return f"start pose (x={x:.4f} m, y={y:.4f} m, yaw={math.degrees(yaw):.2f} deg)"
    t, tu = pose[:3], np.degrees(pose[3:])
    return (f"start pose (t=({t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}) m, "
            f"theta-u=({tu[0]:.2f}, {tu[1]:.2f}, {tu[2]:.2f}) deg)")
