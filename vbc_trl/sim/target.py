"""The ceiling target: four coloured marker discs on a grey board, and where its markers lie
in the camera frame of a robot pose. Pure numpy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: RGB colours of the four markers, in marker order; the feature extractor thresholds on them.
MARKER_COLOURS = np.array(
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]], dtype=np.float64
)
BOARD_COLOUR = (0.9, 0.9, 0.9)
BOARD_THICKNESS = 0.01  # m; the board's lower face is at the ceiling height
DISC_THICKNESS = 0.002  # m; the discs' upper face touches the board


@dataclass(frozen=True)
class TargetGeometry:
    """The ceiling target: marker centres (world x, y in metres), ceiling height, marker radius."""

    markers_xy: np.ndarray  # (N, 2)
    ceiling_height: float
    marker_radius: float

    @property
    def num_markers(self) -> int:
        return int(self.markers_xy.shape[0])


def square_target(centre_xy, side: float, marker_radius: float, ceiling_height: float) -> TargetGeometry:
    """Four markers at the corners of an axis-aligned square, counter-clockwise from the
    (-x, -y) corner: red, green, blue, yellow."""
    half = side / 2.0
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return TargetGeometry(
        markers_xy=np.asarray(centre_xy, dtype=np.float64) + corners,
        ceiling_height=float(ceiling_height),
        marker_radius=float(marker_radius),
    )


def camera_frame_points(pose: np.ndarray, target: TargetGeometry, camera_height: float) -> np.ndarray:
    """Marker centres in the camera frame ``(..., N, 3)`` for robot poses ``(..., 3)``
    ``(x, y, yaw)``; the camera frame is the robot frame raised by ``camera_height``."""
    pose = np.asarray(pose, dtype=np.float64)
    out = np.empty((*pose.shape[:-1], target.num_markers, 3))
    camera_xy(pose, target.markers_xy, out=(out[..., 0], out[..., 1]))
    out[..., 2] = target.ceiling_height - camera_height
    return out


def camera_xy(pose: np.ndarray, xy: np.ndarray, out=None) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ``(X, Y)`` of world points ``xy (N, 2)`` from poses ``(..., 3)``, into
    the arrays ``out`` when given."""
    pose = np.asarray(pose, dtype=np.float64)
    dx = xy[..., :, 0] - pose[..., None, 0]
    dy = xy[..., :, 1] - pose[..., None, 1]
    c, s = np.cos(pose[..., None, 2]), np.sin(pose[..., None, 2])
    X, Y = (None, None) if out is None else out
    return np.add(c * dx, s * dy, out=X), np.add(-s * dx, c * dy, out=Y)


def board_half_extents(target: TargetGeometry) -> np.ndarray:
    """Half sides (x, y) in metres of the board behind the markers: the markers plus a border
    of four marker radii."""
    centre = target.markers_xy.mean(axis=0)
    return np.abs(target.markers_xy - centre).max(axis=0) + 4.0 * target.marker_radius
