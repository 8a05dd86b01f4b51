"""The PyBullet scene: a holonomic base with an upward-looking RGB-D camera under a ceiling
target of four coloured markers.

One ``PyBulletScene`` owns one physics client (DIRECT unless asked otherwise) and passes its
id on every call, so several scenes live side by side in one process or one per worker.
"""

from __future__ import annotations

import math
import os
import sys

import cv2
import numpy as np

from ..store.options import RENDER_WINDOWS
from .camera import CameraModel
from .render_window import image_window, window_projection_matrix
from .robot import ROBOT_URDF
from .target import (
    BOARD_COLOUR,
    BOARD_THICKNESS,
    DISC_THICKNESS,
    MARKER_COLOURS,
    TargetGeometry,
    board_half_extents,
)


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


def camera_buffers(client: int, view: list[float], w: int, h: int, projection: list[float], *,
                   segmentation: bool = False):
    """PyBullet's raw ``(rgba, depth buffer, segmentation mask or None)`` of a ``w x h`` image
    with the settings of every render: tiny renderer, ``shadow=0`` (always passed: PyBullet
    keeps the last value), flat lighting so that marker colours are exact."""
    _, _, rgba, depth, seg = pybullet.getCameraImage(
        w, h, viewMatrix=view, projectionMatrix=projection,
        renderer=pybullet.ER_TINY_RENDERER, shadow=0,
        lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0, lightSpecularCoeff=0.0,
        flags=0 if segmentation else pybullet.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    return rgba, depth, (seg if segmentation else None)


def rgb_and_depth(client: int, camera: CameraModel, view: list[float], w: int, h: int,
                  projection: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """RGB ``(h, w, 3) uint8`` and metric depth ``(h, w)`` of a ``w x h`` image."""
    rgba, depth, _ = camera_buffers(client, view, w, h, projection)
    rgb = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4), cv2.COLOR_RGBA2RGB)
    return rgb, camera.depth_from_buffer(np.asarray(depth).reshape(h, w))


class PyBulletScene:
    """The robot, its camera and the ceiling target in one PyBullet client.

    The base is a chain of prismatic x, prismatic y and revolute yaw joints; ``apply_twist``
    drives it with a robot-frame body twist under velocity control with force limits, over
    ``substeps`` physics steps of one control period, re-expressing the twist in the world
    frame at each substep. The base's real acceleration limits live in
    ``vbc_trl.sim.dynamics``; the motor forces only need to reach each commanded twist within one
    substep (5000 N moves the 20 kg base by 6 m/s per 25 ms substep; 500 N lagged 5 cm
    behind under large jumps), so that the kinematic twin stays exact.

    ``window`` (one of ``RENDER_WINDOWS``) chooses how much of the image the renderer draws;
    the tiny renderer's cost grows with the pixels it draws, the board's most of all
    (``docs/rendered_path.md``). ``render`` always returns the full image: outside the drawn
    window it holds the background, white at the far plane. ``board=False`` leaves the grey
    board out of the scene: the markers are then seen on the white background, where their
    centroids lie up to 0.1 px from those seen on the board (on the board, its lower face
    takes rim pixels from the discs' upper face, which touches it); both stay as close to
    the pinhole projection.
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
        return rgb_and_depth(self.client, self.camera, self.view_matrix(pose), w, h, projection)

    def camera_buffers(
        self, pose: np.ndarray, w: int, h: int, projection: list[float], *,
        segmentation: bool = False,
    ):
        """PyBullet's raw ``(rgba, depth buffer, segmentation mask or None)`` from ``pose``
        (``camera_buffers``)."""
        return camera_buffers(self.client, self.view_matrix(pose), w, h, projection,
                              segmentation=segmentation)

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(physicsClientId=self.client):
            pybullet.disconnect(physicsClientId=self.client)
        self.client = None

    def __del__(self) -> None:  # best effort: a scene dropped without close() frees its client
        try:
            self.close()
        except Exception:
            pass
