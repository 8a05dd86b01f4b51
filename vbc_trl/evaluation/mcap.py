"""Replay one rollout as an MCAP file for Foxglove.

Written with foxglove-sdk into a private ``foxglove.Context`` (so concurrent exports and any
live Foxglove server in the process never share channels). Foxglove's well-known messages
are protobuf-encoded, the scalar topics are JSON with a JSON schema:

- ``/camera/image`` ``foxglove.CompressedImage`` (JPEG, frame ``camera``), cycles ``0..T``;
  the record's own images if it has them, else a synthetic frame (grey background, each found
  marker a filled disc at ``s``) drawn with OpenCV so the annotations have something to sit on;
- ``/camera/annotations`` ``foxglove.ImageAnnotations``: circles at the current features,
  points at the desired features and each marker's trail so far, cycles ``0..T``; shifted by
  half a pixel, since Foxglove puts the origin at the top-left corner of the top-left pixel
  and the record (like ``vbc_trl.sim.camera``) at its centre;
- ``/camera/calibration`` ``foxglove.CameraCalibration`` of the simulated camera (frame
  ``camera``, as the image), cycles ``0..T``: the Image panel projects 3-D scenes with it and
  the 3D panel draws the camera's frustum;
- ``/tf`` ``foxglove.FrameTransform``: the camera's frames at every cycle ``0..T``
  (``world -> base_link -> camera`` for a planar base, ``world -> camera`` for a free camera;
  ``vbc_trl.evaluation.foxglove_scene``);
- ``/scene`` ``foxglove.SceneUpdate`` in ``world``, cycles ``0..T``: the markers as discs of
  their colours, the camera's path so far as a line strip, and its goal position;
- ``/servo/error`` ``{error_px, e: [{u, v}, ...]}`` at cycles ``0..T`` (``null`` where a
  marker was not found), ``/servo/twist`` (``{vx, vy, wz}`` for a planar base, ``{vx, vy, vz,
  wx, wy, wz}`` for a free camera), ``/policy/mix`` ``{x}``, ``/servo/gain`` ``{gain}``
  (``null`` where no command was computed) and ``/rl/reward`` ``{reward}`` at cycles
  ``0..T-1``.

Every message is stamped with simulated time ``cycle * dt`` from 0: log time, publish time
and the header timestamps agree, so Foxglove plays the episode at its real rate.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import foxglove
import numpy as np
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformChannel,
    ImageAnnotationsChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    CircleAnnotation,
    Color,
    CompressedImage,
    ImageAnnotations,
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Timestamp,
)

from ..control.record import EpisodeRecord
from ..store.files import atomic_output
from .foxglove_scene import (
    CAMERA_FRAME,
    ReplayScene,
    calibration,
    replay_scene,
    scene_update,
    transforms,
)

IMAGE_TOPIC = "/camera/image"
ANNOTATIONS_TOPIC = "/camera/annotations"
CALIBRATION_TOPIC = "/camera/calibration"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
ERROR_TOPIC = "/servo/error"
TWIST_TOPIC = "/servo/twist"
MIX_TOPIC = "/policy/mix"
GAIN_TOPIC = "/servo/gain"
REWARD_TOPIC = "/rl/reward"
#: The twist's names: a planar base's, a free camera's.
TWIST_NAMES = {3: ("vx", "vy", "wz"), 6: ("vx", "vy", "vz", "wx", "wy", "wz")}

_NUMBER = {"type": "number"}
_NULLABLE_NUMBER = {"type": ["number", "null"]}
_JSON_SCHEMAS = {
    ERROR_TOPIC: {
        "title": "vbc_trl.ServoError",
        "type": "object",
        "properties": {
            "error_px": _NULLABLE_NUMBER,
            "e": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {"u": _NULLABLE_NUMBER, "v": _NULLABLE_NUMBER},
                },
            },
        },
    },
    TWIST_TOPIC: {
        "title": "vbc_trl.Twist",
        "type": "object",
        "properties": {name: _NUMBER for name in TWIST_NAMES[6]},
    },
    MIX_TOPIC: {"title": "vbc_trl.Mix", "type": "object", "properties": {"x": _NUMBER}},
    GAIN_TOPIC: {"title": "vbc_trl.Gain", "type": "object", "properties": {"gain": _NULLABLE_NUMBER}},
    REWARD_TOPIC: {"title": "vbc_trl.Reward", "type": "object", "properties": {"reward": _NUMBER}},
}

_CURRENT_COLOUR = Color(r=1.0, g=0.2, b=0.2, a=1.0)
_DESIRED_COLOUR = Color(r=0.1, g=0.9, b=0.1, a=1.0)
_TRAIL_COLOUR = Color(r=1.0, g=0.8, b=0.0, a=0.8)
_FEATURE_DIAMETER_PX = 10.0
_JPEG_QUALITY = 90
_SYNTHETIC_BACKGROUND = 200
_SYNTHETIC_MARKER = 40
_SYNTHETIC_RADIUS_PX = 5
#: Foxglove's image coordinates of the centre of pixel (0, 0).
_PIXEL_CENTRE = 0.5


def _sim_time_ns(record: EpisodeRecord, cycle: int) -> int:
    return round(cycle * record.dt * 1e9)


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _finite_or_none(value: float) -> float | None:
    """JSON has no NaN: unknown values are written as ``null``."""
    return float(value) if math.isfinite(value) else None


def _synthetic_jpeg(record: EpisodeRecord, cycle: int) -> bytes:
    """A stand-in camera frame for records without images: the found markers as dark discs
    at their measured features on a grey background, JPEG-encoded."""
    width, height = record.image_size
    image = np.full((height, width), _SYNTHETIC_BACKGROUND, dtype=np.uint8)
    for (u, v), found in zip(record.s[cycle], record.found[cycle], strict=True):
        if found:
            cv2.circle(
                image,
                (round(u), round(v)),
                _SYNTHETIC_RADIUS_PX,
                _SYNTHETIC_MARKER,
                -1,
                cv2.LINE_AA,
            )
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY])
    if not ok:
        raise RuntimeError("OpenCV failed to encode the synthetic frame as JPEG")
    return jpeg.tobytes()


def _point(u: float, v: float) -> Point2:
    """The Foxglove image point of the record's pixel coordinates ``(u, v)``."""
    return Point2(x=float(u) + _PIXEL_CENTRE, y=float(v) + _PIXEL_CENTRE)


def _annotations(record: EpisodeRecord, cycle: int, stamp: Timestamp) -> ImageAnnotations:
    """Current features as circles, desired features as points, and each found marker's
    trail over cycles ``0..cycle``."""
    s, found = record.s[: cycle + 1], record.found[: cycle + 1]
    circles = [
        CircleAnnotation(
            timestamp=stamp,
            position=_point(u, v),
            diameter=_FEATURE_DIAMETER_PX,
            thickness=2.0,
            outline_color=_CURRENT_COLOUR,
        )
        for (u, v), is_found in zip(s[-1], found[-1], strict=True)
        if is_found
    ]
    desired = PointsAnnotation(
        timestamp=stamp,
        type=PointsAnnotationType.Points,
        points=[_point(u, v) for u, v in record.s_star],
        outline_color=_DESIRED_COLOUR,
        thickness=_FEATURE_DIAMETER_PX / 2,
    )
    trails = [
        PointsAnnotation(
            timestamp=stamp,
            type=PointsAnnotationType.LineStrip,
            points=[_point(u, v) for u, v in s[found[:, i], i]],
            outline_color=_TRAIL_COLOUR,
            thickness=1.5,
        )
        for i in range(record.num_features)
    ]
    return ImageAnnotations(timestamp=stamp, circles=circles, points=[desired, *trails])


def _log_rollout(record: EpisodeRecord, context: foxglove.Context, scene: ReplayScene) -> None:
    """Log every message of ``record`` to the channels of ``context``, cycle by cycle."""
    images = CompressedImageChannel(IMAGE_TOPIC, context=context)
    annotations = ImageAnnotationsChannel(ANNOTATIONS_TOPIC, context=context)
    calibrations = CameraCalibrationChannel(CALIBRATION_TOPIC, context=context)
    tf = FrameTransformChannel(TF_TOPIC, context=context)
    scenes = SceneUpdateChannel(SCENE_TOPIC, context=context)
    path = scene.camera_positions(record.pose)
    goal = scene.camera_positions(record.goal_pose[None])[0]
    twist_names = TWIST_NAMES[record.twist.shape[1]]
    scalars = {
        topic: foxglove.Channel(topic, schema=schema, context=context)
        for topic, schema in _JSON_SCHEMAS.items()
    }
    error = record.visible_features() - record.s_star
    for cycle in range(record.cycles + 1):
        ns = _sim_time_ns(record, cycle)
        stamp = _timestamp(ns)
        jpeg = record.images[cycle] if record.images is not None else _synthetic_jpeg(record, cycle)
        images.log(
            CompressedImage(timestamp=stamp, frame_id=CAMERA_FRAME, data=jpeg, format="jpeg"),
            log_time=ns,
        )
        annotations.log(_annotations(record, cycle, stamp), log_time=ns)
        calibrations.log(calibration(scene, stamp), log_time=ns)
        for transform in transforms(scene, record.pose[cycle], stamp):
            tf.log(transform, log_time=ns)
        scenes.log(scene_update(scene, path[: cycle + 1], goal, stamp), log_time=ns)
        per_marker = [{"u": _finite_or_none(u), "v": _finite_or_none(v)} for u, v in error[cycle]]
        scalars[ERROR_TOPIC].log(
            {"error_px": _finite_or_none(record.error_px[cycle]), "e": per_marker}, log_time=ns
        )
        if cycle < record.cycles:  # what was applied after this measurement
            twist = dict(zip(twist_names, record.twist[cycle].tolist(), strict=True))
            scalars[TWIST_TOPIC].log(twist, log_time=ns)
            scalars[MIX_TOPIC].log({"x": record.mix[cycle]}, log_time=ns)
            scalars[GAIN_TOPIC].log({"gain": _finite_or_none(record.gain[cycle])}, log_time=ns)
            scalars[REWARD_TOPIC].log({"reward": record.reward[cycle]}, log_time=ns)


def export_rollout(record: EpisodeRecord, path: str | os.PathLike, *, scenario: str = "paper") -> Path:
    """Write ``record``, an episode of ``scenario`` (a name or a ``.yaml`` path), to the MCAP
    file ``path`` (replacing it atomically) and return it.

    The scenario gives what the record does not hold: the camera's intrinsics, the markers
    and the camera's mounting (``foxglove_scene.replay_scene``). The episode's outcome
    (method, success, lost, truncated, cycles, dt) is stored as MCAP metadata ``episode``.
    """
    final = Path(path)
    scene = replay_scene(scenario, record.image_size)
    context = foxglove.Context()
    with atomic_output(final) as tmp:
        with foxglove.open_mcap(tmp, context=context) as writer:
            _log_rollout(record, context, scene)
            writer.write_metadata(
                "episode",
                {
                    "method": record.method,
                    "success": str(bool(record.success)),
                    "lost": str(bool(record.lost)),
                    "truncated": str(bool(record.truncated)),
                    "cycles": str(record.cycles),
                    "dt": repr(float(record.dt)),
                    "scenario": str(scenario),
                },
            )
    return final
