"""The PyBullet scene: a holonomic base with an upward-looking RGB-D camera under a ceiling
target of four coloured markers. No TorchRL here.

One ``PyBulletScene`` owns one physics client (DIRECT unless asked otherwise) and passes its
id on every call, so several scenes live side by side in one process or one per worker.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .servo import CameraIntrinsics


def _import_pybullet():
    """Import pybullet without its build-time banner on stderr, so that command-line errors
    stay one line."""
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


pybullet = _import_pybullet()

ASSETS = Path(__file__).resolve().parent.parent / "envs" / "assets"
ROBOT_URDF = ASSETS / "holonomic_base.urdf"

#: RGB colours of the four markers, in marker order; the feature extractor thresholds on them.
MARKER_COLOURS = np.array(
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]], dtype=np.float64
)
BOARD_COLOUR = (0.9, 0.9, 0.9)
BOARD_THICKNESS = 0.01  # m; the board's lower face is at the ceiling height
DISC_THICKNESS = 0.002  # m; the discs' upper face touches the board
#: What ``PyBulletScene.render`` asks the renderer to draw (``docs/rendered_path.md``):
#: ``full`` the whole image; ``target`` only the window that the board and markers cover
#: (the image is the same but for a rare pixel on a triangle edge, where float rounding
#: differs); ``markers`` only the window of the marker discs (the features are the same; the
#: board outside that window is left as background).
RENDER_WINDOWS = ("full", "target", "markers")
#: Pixels added on each side of a predicted window, beyond the rounding to whole pixels.
WINDOW_MARGIN_PX = 2


@dataclass(frozen=True)
class TargetGeometry:
    """The ceiling target: marker centres (world x, y in metres), ceiling height, marker radius."""

    markers_xy: np.ndarray  # (N, 2)
    ceiling_height: float
    marker_radius: float

    @property
    def num_markers(self) -> int:
        return int(self.markers_xy.shape[0])


@dataclass(frozen=True)
class CameraModel:
    """An ideal pinhole camera as PyBullet renders it: vertical field of view, image size and
    clipping planes. The principal point follows the tiny renderer's pixel convention, measured
    in ``docs/geometry.md`` (``tests/test_scene.py`` re-measures it): ``cx = W / 2`` and
    ``cy = H / 2 - 1`` in index units, half a pixel off the naive ``(W - 1) / 2`` on each axis
    (0.7 px in all)."""

    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    near: float = 0.05
    far: float = 5.0

    def projection_matrix(self) -> list[float]:
        return pybullet.computeProjectionMatrixFOV(
            fov=self.fov_deg, aspect=self.width / self.height, nearVal=self.near, farVal=self.far
        )

    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics derived from PyBullet's own projection matrix (column-major 4x4)."""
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


def camera_frame_points(pose: np.ndarray, target: TargetGeometry, camera_height: float) -> np.ndarray:
    """Marker centres in the camera frame ``(..., N, 3)`` for robot poses ``(..., 3)``
    ``(x, y, yaw)``; the camera frame is the robot frame raised by ``camera_height``."""
    X, Y = _camera_xy(pose, target.markers_xy)
    Z = np.full_like(X, target.ceiling_height - camera_height)
    return np.stack((X, Y, Z), axis=-1)


def _camera_xy(pose: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ``(X, Y)`` of world points ``xy (N, 2)`` from poses ``(..., 3)``."""
    pose = np.asarray(pose, dtype=np.float64)
    dx = xy[..., :, 0] - pose[..., None, 0]
    dy = xy[..., :, 1] - pose[..., None, 1]
    c, s = np.cos(pose[..., None, 2]), np.sin(pose[..., None, 2])
    return c * dx + s * dy, -s * dx + c * dy


def board_half_extents(target: TargetGeometry) -> np.ndarray:
    """Half sides (x, y) in metres of the board behind the markers: the markers plus a border
    of four marker radii."""
    centre = target.markers_xy.mean(axis=0)
    return np.abs(target.markers_xy - centre).max(axis=0) + 4.0 * target.marker_radius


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
        X, Y = _camera_xy(pose, corners)
        Z = np.array([z_ceiling, z_ceiling + BOARD_THICKNESS])[:, None]
        u, v = camera.fx * X / Z + camera.cx, camera.fy * Y / Z + camera.cy
        lo = np.array([u.min(), v.min()])
        hi = np.array([u.max(), v.max()])
    else:
        X, Y = _camera_xy(pose, target.markers_xy)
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


class PyBulletScene:
    """The robot, its camera and the ceiling target in one PyBullet client.

    The base is a chain of prismatic x, prismatic y and revolute yaw joints; ``apply_twist``
    drives it with a robot-frame body twist under velocity control with force limits, over
    ``substeps`` physics steps of one control period, re-expressing the twist in the world
    frame at each substep. The base's real acceleration limits live in
    ``vbc_trl.dynamics``; the motor forces only need to reach each commanded twist within one
    substep (5000 N moves the 20 kg base by 6 m/s per 25 ms substep; 500 N lagged 5 cm
    behind under large jumps), so that the kinematic twin stays exact.

    ``window`` (one of ``RENDER_WINDOWS``) chooses how much of the image the renderer draws;
    the tiny renderer's cost grows with the pixels it draws, the board's most of all
    (``docs/rendered_path.md``). ``render`` always returns the full image: outside the drawn
    window it holds the background, white at the far plane. ``board=False`` leaves the grey
    board out of the scene: the markers are then seen on the white background, and their
    centroids move by up to 0.1 px (the board's lower face no longer takes rim pixels from
    the discs' upper face, which touches it), as close to the pinhole projection as before.
    """

    def __init__(
        self,
        target: TargetGeometry,
        camera: CameraModel,
        *,
        control_period: float = 0.1,
        substeps: int = 4,
        max_force: float = 5000.0,
        max_torque: float = 2000.0,
        window: str = "full",
        board: bool = True,
        gui: bool = False,
    ) -> None:
        if substeps < 1:
            raise ValueError(f"substeps={substeps!r} is not allowed: must be >= 1")
        if window not in RENDER_WINDOWS:
            raise ValueError(
                f"window={window!r} is not allowed: choose one of {', '.join(RENDER_WINDOWS)}"
            )
        self.window = window
        self.board = bool(board)
        self.target = target
        self.camera = camera
        self.control_period = float(control_period)
        self.substeps = int(substeps)
        self._forces = [max_force, max_force, max_torque]
        self.client = pybullet.connect(pybullet.GUI if gui else pybullet.DIRECT)
        cid = self.client
        pybullet.resetSimulation(physicsClientId=cid)
        pybullet.setGravity(0, 0, -9.81, physicsClientId=cid)
        pybullet.setTimeStep(self.control_period / self.substeps, physicsClientId=cid)
        self.robot = pybullet.loadURDF(
            str(ROBOT_URDF), useFixedBase=True, physicsClientId=cid
        )
        self._joints = [0, 1, 2]
        # Disable the default velocity motors' damping so that only our commands act.
        for j in self._joints:
            pybullet.changeDynamics(
                self.robot, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                physicsClientId=cid,
            )
        self.camera_height = float(
            pybullet.getLinkState(
                self.robot, 3, computeForwardKinematics=True, physicsClientId=cid
            )[4][2]
        )
        self._build_target()
        self._projection = camera.projection_matrix()
        self._intrinsics = camera.intrinsics()
        self._far_depth = float(camera.depth_from_buffer(np.ones(1))[0])

    def _build_target(self) -> None:
        """A light-grey target board on the ceiling (unless ``board=False``), the marker discs just
        below it. The board spans the markers plus a border, not the whole ceiling: the tiny
        renderer pays for every covered pixel (a full-view ceiling costs about 18 ms per
        320x240 frame)."""
        cid = self.client
        t = self.target
        self.board_body = None
        self.marker_bodies = []
        if self.board:
            self._build_board()
        for (mx, my), colour in zip(t.markers_xy, MARKER_COLOURS, strict=False):
            disc = pybullet.createVisualShape(
                pybullet.GEOM_CYLINDER, radius=t.marker_radius, length=DISC_THICKNESS,
                rgbaColor=[*colour, 1.0], physicsClientId=cid,
            )
            body = pybullet.createMultiBody(
                baseMass=0, baseVisualShapeIndex=disc,
                basePosition=[float(mx), float(my), t.ceiling_height - DISC_THICKNESS / 2],
                physicsClientId=cid,
            )
            self.marker_bodies.append(body)

    def _build_board(self) -> None:
        cid = self.client
        t = self.target
        centre = t.markers_xy.mean(axis=0)
        half = board_half_extents(t)
        board = pybullet.createVisualShape(
            pybullet.GEOM_BOX,
            halfExtents=[float(half[0]), float(half[1]), BOARD_THICKNESS / 2],
            rgbaColor=[*BOARD_COLOUR, 1.0], physicsClientId=cid,
        )
        z = t.ceiling_height + BOARD_THICKNESS / 2
        self.board_body = pybullet.createMultiBody(
            baseMass=0, baseVisualShapeIndex=board,
            basePosition=[float(centre[0]), float(centre[1]), z], physicsClientId=cid,
        )

    # -- state -----------------------------------------------------------------------------
    def reset(self, pose: np.ndarray) -> None:
        """Place the robot at ``(x, y, yaw)`` at rest."""
        for j, q in zip(self._joints, pose, strict=True):
            pybullet.resetJointState(
                self.robot, j, targetValue=float(q), targetVelocity=0.0, physicsClientId=self.client
            )

    def pose(self) -> np.ndarray:
        states = pybullet.getJointStates(self.robot, self._joints, physicsClientId=self.client)
        return np.array([s[0] for s in states], dtype=np.float64)

    def apply_twist(self, twist: np.ndarray) -> np.ndarray:
        """Drive the base with body twist ``(vx, vy, wz)`` for one control period; returns the
        new pose."""
        vx, vy, wz = (float(v) for v in twist)
        cid = self.client
        for _ in range(self.substeps):
            yaw = pybullet.getJointState(self.robot, 2, physicsClientId=cid)[0]
            c, s = math.cos(yaw), math.sin(yaw)
            pybullet.setJointMotorControlArray(
                self.robot, self._joints, pybullet.VELOCITY_CONTROL,
                targetVelocities=[c * vx - s * vy, s * vx + c * vy, wz],
                forces=self._forces, physicsClientId=cid,
            )
            pybullet.stepSimulation(physicsClientId=cid)
        return self.pose()

    # -- camera ----------------------------------------------------------------------------
    def view_matrix(self, pose: np.ndarray) -> list[float]:
        """OpenGL view matrix of the upward camera: image right = robot forward, image down =
        robot left (see ``docs/geometry.md``)."""
        x, y, yaw = (float(v) for v in pose)
        eye = [x, y, self.camera_height]
        return pybullet.computeViewMatrix(
            cameraEyePosition=eye,
            cameraTargetPosition=[x, y, self.camera_height + 1.0],
            cameraUpVector=[math.sin(yaw), -math.cos(yaw), 0.0],
            physicsClientId=self.client,
        )

    def render(self, pose: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """RGB image ``(H, W, 3) uint8`` and metric depth ``(H, W)`` seen from ``pose``
        (default: the robot's current pose), with the tiny software renderer and flat
        lighting so that marker colours are exact. With ``window`` other than ``full``, only
        the predicted window is drawn (``image_window``) and the rest is background."""
        pose = self.pose() if pose is None else pose
        w, h = self.camera.width, self.camera.height
        if self.window == "full":
            return self.draw(pose, w, h, self._projection)
        rgb = np.full((h, w, 3), 255, dtype=np.uint8)
        depth = np.full((h, w), self._far_depth)
        board = self.window == "target" and self.board
        window = image_window(pose, self.target, self._intrinsics, self.camera_height, board=board)
        if window is not None:
            j0, i0, ww, wh = window
            projection = window_projection_matrix(self._projection, w, h, window)
            rgb[i0 : i0 + wh, j0 : j0 + ww], depth[i0 : i0 + wh, j0 : j0 + ww] = self.draw(
                pose, ww, wh, projection
            )
        return rgb, depth

    def draw(
        self, pose: np.ndarray, w: int, h: int, projection: list[float]
    ) -> tuple[np.ndarray, np.ndarray]:
        """RGB ``(h, w, 3) uint8`` and metric depth ``(h, w)`` of a ``w x h`` image from
        ``pose`` through ``projection`` (the full image's, or a window's)."""
        rgba, depth, _ = self.camera_buffers(pose, w, h, projection)
        rgb = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4), cv2.COLOR_RGBA2RGB)
        return rgb, self.camera.depth_from_buffer(np.asarray(depth).reshape(h, w))

    def camera_buffers(
        self, pose: np.ndarray, w: int, h: int, projection: list[float], *,
        segmentation: bool = False,
    ):
        """PyBullet's raw ``(rgba, depth buffer, segmentation mask or None)`` with the settings
        of every render: tiny renderer, ``shadow=0`` (always passed: PyBullet keeps the last
        value), flat lighting so that marker colours are exact."""
        _, _, rgba, depth, seg = pybullet.getCameraImage(
            w, h, viewMatrix=self.view_matrix(pose), projectionMatrix=projection,
            renderer=pybullet.ER_TINY_RENDERER, shadow=0,
            lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0, lightSpecularCoeff=0.0,
            flags=0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        return rgba, depth, (seg if segmentation else None)

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(physicsClientId=self.client):
            pybullet.disconnect(physicsClientId=self.client)
        self.client = None

    def __del__(self) -> None:  # best effort: a scene dropped without close() frees its client
        try:
            self.close()
        except Exception:
            pass
