"""The 3-D side of a Foxglove replay: where the camera is, what it sees through, and the world
it moves in, as Foxglove's well-known messages.

A record holds poses and pixels; Foxglove's 3D panel and the Image panel's 3-D overlay need
more: the camera's intrinsics (``foxglove.CameraCalibration``, so a panel can project), the
frames (``foxglove.FrameTransform``) and the scene (``foxglove.SceneUpdate``: the markers and
the camera's path). ``ReplayScene`` gathers what the scenario fixes, and the functions below
turn it and one cycle of a record into messages.

Frames: ``world`` is the scenario's frame (the floor for a planar base, the target's frame for
a free camera); ``camera`` is the optical frame of ``vbc_trl.sim.camera`` (``+x`` along ``u``,
``+y`` along ``v``, ``+z`` the optical axis), the frame of the image and of its calibration.
A planar base adds ``base_link`` between them: ``world -> base_link`` from the pose
``(x, y, yaw)``, ``base_link -> camera`` raised by the camera height (the camera frame is the
robot frame raised, ``vbc_trl.sim.target.camera_frame_points``). A free camera's pose is
``wMc`` itself: ``world -> camera``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CylinderPrimitive,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from ..sim import robot
from ..sim.camera import CameraIntrinsics
from ..sim.scenarios import CameraScenario, load_scenario
from ..sim.sim_config import SimConfig
from ..sim.target import DISC_THICKNESS, MARKER_COLOURS

WORLD_FRAME, BASE_FRAME, CAMERA_FRAME = "world", "base_link", "camera"
MARKERS_ENTITY, PATH_ENTITY, GOAL_ENTITY = "markers", "camera_path", "camera_goal"
_PATH_COLOUR = Color(r=1.0, g=0.8, b=0.0, a=1.0)
_GOAL_COLOUR = Color(r=0.1, g=0.9, b=0.1, a=0.8)
_PATH_THICKNESS_PX = 3.0
_GOAL_DIAMETER_M = 0.03
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


@dataclass(frozen=True)
class ReplayScene:
    """What a replay shows beyond its record: the camera's intrinsics, the markers' centres
    ``(N, 3)`` (m, world frame) with their RGB colours ``(N, 3)`` and radius (m), and the
    camera's height above ``base_link`` (m) for a planar base, ``None`` for a free camera."""

    intrinsics: CameraIntrinsics
    markers: np.ndarray
    colours: np.ndarray
    marker_radius: float
    camera_height: float | None

    def camera_positions(self, poses: np.ndarray) -> np.ndarray:
        """The camera's optical centres ``(T, 3)`` in ``world`` for a record's poses ``(T, P)``."""
        poses = np.asarray(poses, dtype=np.float64)
        if self.camera_height is None:
            return poses[:, :3].copy()
        return np.column_stack([poses[:, :2], np.full(len(poses), self.camera_height)])


def replay_scene(scenario: str, image_size: Sequence[int]) -> ReplayScene:
    """The ``ReplayScene`` of ``scenario`` (a name or a ``.yaml`` path) for images of
    ``image_size`` ``(W, H)``: the intrinsics the simulator derives for that size and the
    scenario's field of view, the markers where the simulator puts them."""
    width, height = (int(n) for n in image_size)
    config = SimConfig(scenario=scenario, features="analytic", width=width, height=height)
    intrinsics = config.camera_model().intrinsics()
    spec = load_scenario(scenario)
    if isinstance(spec, CameraScenario):
        markers, radius, height_m = spec.points, spec.marker_radius, None
    else:
        target = spec.target
        markers = np.column_stack([target.markers_xy, np.full(target.num_markers, target.ceiling_height)])
        radius, height_m = target.marker_radius, robot.camera_height()
    colours = MARKER_COLOURS[np.arange(len(markers)) % len(MARKER_COLOURS)]
    return ReplayScene(intrinsics, np.array(markers, dtype=np.float64), colours, float(radius), height_m)


def calibration(scene: ReplayScene, stamp: Timestamp) -> CameraCalibration:
    """The camera's ``CameraCalibration`` in ``CAMERA_FRAME``: no distortion, ``K`` and
    ``P = [K | 0]`` in OpenCV's pixel convention (the centre of pixel ``(0, 0)`` at
    ``(0, 0)``), the convention of ``vbc_trl.sim.camera``."""
    c = scene.intrinsics
    K = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    return CameraCalibration(
        timestamp=stamp, frame_id=CAMERA_FRAME, width=c.width, height=c.height,
        distortion_model="plumb_bob", D=[0.0] * 5, K=K,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _quaternion_of_thetau(u: np.ndarray) -> Quaternion:
    angle = float(np.linalg.norm(u))
    axis = np.asarray(u) / angle if angle > 0 else np.zeros(3)
    x, y, z = (float(a) for a in axis * math.sin(angle / 2))
    return Quaternion(x=x, y=y, z=z, w=math.cos(angle / 2))


def transforms(scene: ReplayScene, pose: np.ndarray, stamp: Timestamp) -> list[FrameTransform]:
    """The frames of one pose: ``world -> base_link -> camera`` for a planar ``(x, y, yaw)``,
    ``world -> camera`` for a free camera's ``wMc`` ``(t, theta-u)``."""
    if scene.camera_height is None:
        t = pose[:3]
        return [FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=CAMERA_FRAME,
                               translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                               rotation=_quaternion_of_thetau(pose[3:]))]
    x, y, yaw = pose
    return [
        FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=BASE_FRAME,
                       translation=Vector3(x=float(x), y=float(y), z=0.0),
                       rotation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
        FrameTransform(timestamp=stamp, parent_frame_id=BASE_FRAME, child_frame_id=CAMERA_FRAME,
                       translation=Vector3(x=0.0, y=0.0, z=float(scene.camera_height)),
                       rotation=_IDENTITY),
    ]


def _point(p: np.ndarray) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def scene_update(scene: ReplayScene, path: np.ndarray, goal: np.ndarray, stamp: Timestamp) -> SceneUpdate:
    """The world at one cycle, in ``WORLD_FRAME``: the markers as thin discs of their colours
    at their centres (faces perpendicular to ``z``), the camera's path so far ``path`` ``(k, 3)``
    as a line strip, and its goal position ``goal`` ``(3,)`` as a sphere. Each entity keeps its
    id, so every update replaces the one before."""
    discs = [
        CylinderPrimitive(
            pose=Pose(position=Vector3(x=float(m[0]), y=float(m[1]), z=float(m[2])), orientation=_IDENTITY),
            size=Vector3(x=2 * scene.marker_radius, y=2 * scene.marker_radius, z=DISC_THICKNESS),
            bottom_scale=1.0, top_scale=1.0,
            color=Color(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=1.0),
        )
        for m, c in zip(scene.markers, scene.colours, strict=True)
    ]
    origin = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_IDENTITY)
    line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=origin, thickness=_PATH_THICKNESS_PX,
                         scale_invariant=True, points=[_point(p) for p in path], color=_PATH_COLOUR)
    target = SpherePrimitive(
        pose=Pose(position=Vector3(x=float(goal[0]), y=float(goal[1]), z=float(goal[2])), orientation=_IDENTITY),
        size=Vector3(x=_GOAL_DIAMETER_M, y=_GOAL_DIAMETER_M, z=_GOAL_DIAMETER_M), color=_GOAL_COLOUR,
    )
    return SceneUpdate(entities=[
        SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=MARKERS_ENTITY, cylinders=discs),
        SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=PATH_ENTITY, lines=[line]),
        SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=GOAL_ENTITY, spheres=[target]),
    ])
