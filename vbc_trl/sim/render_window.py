"""Rendering only the part of the image the target covers: the pixel window it occupies,
predicted by the pinhole model, and the off-axis projection that renders that window on the
image's own pixel grid (``docs/rendered_path.md``). Pure numpy."""

from __future__ import annotations

import numpy as np

from .camera import CameraIntrinsics
from .target import BOARD_THICKNESS, DISC_THICKNESS, TargetGeometry, board_half_extents, camera_xy

#: Pixels added on each side of a predicted window, beyond the rounding to whole pixels.
WINDOW_MARGIN_PX = 2


def image_window(
    pose: np.ndarray,
    target: TargetGeometry,
    camera: CameraIntrinsics,
    camera_height: float,
    *,
    board: bool = True,
    margin_px: int = WINDOW_MARGIN_PX,
) -> tuple[int, int, int, int] | None:
    """The pixel window ``(j0, i0, w, h)`` (first column, first row, width, height) that
    holds every pixel the target covers from ``pose``, predicted by the pinhole model: the
    board's box (``board=True``) or only the marker discs, plus ``margin_px`` on each side,
    clipped to the image. ``None`` when none of it is in the image.

    A pixel ``(i, j)`` samples the scene at ``(u, v) = (j, i)`` (``docs/geometry.md``), so the
    pixels that a shape covers lie between the floor and the ceiling of its projected extent.
    """
    z_ceiling = target.ceiling_height - camera_height
    if board:
        centre = target.markers_xy.mean(axis=0)
        half = board_half_extents(target)
        corners = centre + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
        X, Y = camera_xy(pose, corners)
        Z = np.array([z_ceiling, z_ceiling + BOARD_THICKNESS])[:, None]
        u, v = camera.fx * X / Z + camera.cx, camera.fy * Y / Z + camera.cy
        lo = np.array([u.min(), v.min()])
        hi = np.array([u.max(), v.max()])
    else:
        X, Y = camera_xy(pose, target.markers_xy)
        Z = np.array([z_ceiling - DISC_THICKNESS, z_ceiling])[:, None]
        u, v = camera.fx * X / Z + camera.cx, camera.fy * Y / Z + camera.cy
        ru, rv = camera.fx * target.marker_radius / Z, camera.fy * target.marker_radius / Z
        lo = np.array([(u - ru).min(), (v - rv).min()])
        hi = np.array([(u + ru).max(), (v + rv).max()])
    j0, i0 = (int(x) for x in np.floor(lo) - margin_px)
    j1, i1 = (int(x) for x in np.ceil(hi) + margin_px)
    j0, i0 = max(j0, 0), max(i0, 0)
    j1, i1 = min(j1, camera.width - 1), min(i1, camera.height - 1)
    if j0 > j1 or i0 > i1:
        return None
    return j0, i0, j1 - j0 + 1, i1 - i0 + 1


def window_projection_matrix(
    projection: list[float], width: int, height: int, window: tuple[int, int, int, int]
) -> list[float]:
    """An off-axis OpenGL projection matrix (column-major, like ``projection``) that renders
    only ``window = (j0, i0, w, h)`` of a ``width x height`` image as a ``w x h`` image on
    the same pixel grid: pixel ``(i, j)`` of the window is pixel ``(i0 + i, j0 + j)`` of the
    full image. The tiny renderer samples pixel ``(i, j)`` at the normalised device
    coordinates ``x = 2 j / W - 1``, ``y = 2 (H - 1 - i) / H - 1``; the window's clip
    coordinates are an affine map of the full image's."""
    j0, i0, w, h = window
    M = np.asarray(projection, dtype=np.float64).reshape(4, 4).T
    out = M.copy()
    out[0] = width / w * M[0] + (width - 2 * j0 - w) / w * M[3]
    out[1] = height / h * M[1] + (2 * i0 + h - height) / h * M[3]
    return out.T.reshape(-1).tolist()
