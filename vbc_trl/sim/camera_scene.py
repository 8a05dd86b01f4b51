"""The PyBullet scene of a free camera: the target's points drawn as coloured discs on a grey
board in the target's plane, rendered from any camera pose. No robot: the camera's motion is
``FreeCameraMotion``'s.

The discs are centred on the points, in the plane ``z = 0`` of the target frame, facing
``-z``, where the cameras are; the board lies behind them. (The tiny renderer's image of a
thin disc matches the projection of its centre plane best: 0.07 to 0.16 px at 640x480, against
0.24 to 0.35 px for its front face.) A camera pose is a ``wMc``
pose vector (``vbc_trl.sim.se3``) in ViSP's camera frame (x right, y down, z the optical
axis), so the image is the one the analytic projection predicts, with the pixel convention of
``vbc_trl.sim.camera``.
"""

from __future__ import annotations

import numpy as np

from .camera import CameraModel
from .free_camera import points_in_camera
from .render_window import WINDOW_MARGIN_PX, window_projection_matrix
from .scene import pybullet, rgb_and_depth
from .se3 import homogeneous
from .target import BOARD_COLOUR, BOARD_THICKNESS, DISC_THICKNESS, MARKER_COLOURS

#: How much of the image ``CameraScene.render`` draws: all of it, or the window of the discs.
CAMERA_WINDOWS = ("full", "markers")


def disc_window(points: np.ndarray, radius: float, wMc: np.ndarray, camera, margin_px: int = WINDOW_MARGIN_PX):
    """The pixel window ``(j0, i0, w, h)`` that holds the images of discs of ``radius`` at the
    target-plane ``points`` ``(N, 3)`` seen from ``wMc``: the projected corners of each disc's
    bounding square (a perspective image of a convex set lies in the hull of its corners'),
    plus ``margin_px``, clipped to the image; ``None`` when a disc is behind the camera or the
    window misses the image."""
    offsets = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64) * radius
    corners = (points[:, None, :] + offsets[None]).reshape(-1, 3)
    p = points_in_camera(wMc, corners)
    if np.any(p[:, 2] <= 0):
        return None
    u = camera.fx * p[:, 0] / p[:, 2] + camera.cx
    v = camera.fy * p[:, 1] / p[:, 2] + camera.cy
    j0, i0 = int(np.floor(u.min())) - margin_px, int(np.floor(v.min())) - margin_px
    j1, i1 = int(np.ceil(u.max())) + margin_px, int(np.ceil(v.max())) + margin_px
    j0, i0, j1, i1 = max(j0, 0), max(i0, 0), min(j1, camera.width - 1), min(i1, camera.height - 1)
    if j0 > j1 or i0 > i1:
        return None
    return j0, i0, j1 - j0 + 1, i1 - i0 + 1


class CameraScene:
    """The target of points in one PyBullet client (DIRECT), rendered from free camera poses."""

    def __init__(self, points: np.ndarray, marker_radius: float, camera: CameraModel, *,
                 window: str = "markers", board: bool = True) -> None:
        if window not in CAMERA_WINDOWS:
            raise ValueError(f"window={window!r} is not allowed for a free camera: choose one of "
                             f"{', '.join(CAMERA_WINDOWS)}")
        self.points = np.asarray(points, dtype=np.float64)
        self.radius = float(marker_radius)
        self.camera = camera
        self.window = window
        self._intrinsics = camera.intrinsics()
        self._projection = camera.projection_matrix()
        self.client = pybullet.connect(pybullet.DIRECT)
        cid = self.client
        pybullet.resetSimulation(physicsClientId=cid)
        if board:
            half = np.abs(self.points[:, :2] - self.points[:, :2].mean(0)).max(0) + 4 * self.radius
            shape = pybullet.createVisualShape(
                pybullet.GEOM_BOX, halfExtents=[float(half[0]), float(half[1]), BOARD_THICKNESS / 2],
                rgbaColor=[*BOARD_COLOUR, 1.0], physicsClientId=cid)
            centre = self.points.mean(0)
            pybullet.createMultiBody(baseMass=0, baseVisualShapeIndex=shape, physicsClientId=cid,
                                     basePosition=[float(centre[0]), float(centre[1]),
                                                   float(centre[2]) + (DISC_THICKNESS + BOARD_THICKNESS) / 2])
        for point, colour in zip(self.points, MARKER_COLOURS, strict=False):
            disc = pybullet.createVisualShape(pybullet.GEOM_CYLINDER, radius=self.radius, length=DISC_THICKNESS,
                                              rgbaColor=[*colour, 1.0], physicsClientId=cid)
            pybullet.createMultiBody(baseMass=0, baseVisualShapeIndex=disc, physicsClientId=cid,
                                     basePosition=[float(point[0]), float(point[1]), float(point[2])])
        self._far_depth = float(camera.depth_from_buffer(np.ones(1))[0])

    def view_matrix(self, wMc: np.ndarray) -> list[float]:
        """OpenGL view matrix of a camera at ``wMc``: looking along its z axis, its y axis
        down in the image."""
        eye, R = wMc[:3, 3], wMc[:3, :3]
        return pybullet.computeViewMatrix(
            cameraEyePosition=eye.tolist(), cameraTargetPosition=(eye + R[:, 2]).tolist(),
            cameraUpVector=(-R[:, 1]).tolist(), physicsClientId=self.client)

    def render(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RGB ``(H, W, 3) uint8`` and metric depth ``(H, W)`` seen from the pose vector
        ``pose``; with ``window="markers"`` only the discs' window is drawn."""
        wMc = homogeneous(np.asarray(pose, dtype=np.float64))
        w, h = self.camera.width, self.camera.height
        view = self.view_matrix(wMc)
        if self.window == "full":
            return rgb_and_depth(self.client, self.camera, view, w, h, self._projection)
        rgb = np.full((h, w, 3), 255, dtype=np.uint8)
        depth = np.full((h, w), self._far_depth)
        window = disc_window(self.points, self.radius, wMc, self._intrinsics)
        if window is not None:
            j0, i0, ww, wh = window
            projection = window_projection_matrix(self._projection, w, h, window)
            rgb[i0:i0 + wh, j0:j0 + ww], depth[i0:i0 + wh, j0:j0 + ww] = rgb_and_depth(
                self.client, self.camera, view, ww, wh, projection)
        return rgb, depth

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(physicsClientId=self.client):
            pybullet.disconnect(physicsClientId=self.client)
        self.client = None
