"""The replay's 3-D scene: the scenario's markers and camera, and frames that agree with the
pose conventions of ``vbc_trl.sim`` (checked against ``sim.se3`` and the target's geometry)."""

import numpy as np
import pytest
from foxglove.messages import Timestamp
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from vbc_trl.evaluation.foxglove_scene import replay_scene, transforms
from vbc_trl.sim import robot
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.se3 import rotation_from_thetau
from vbc_trl.sim.target import camera_frame_points

STAMP = Timestamp(0, 0)


def _decoded(transforms_):
    """Decoded copies of foxglove-sdk messages (which expose no fields), as a reader sees them."""
    schema = transforms_[0].get_schema()
    record = Schema(id=1, name=schema.name, encoding=schema.encoding, data=schema.data)
    decode = DecoderFactory().decoder_for("protobuf", record)
    return [decode(message.encode()) for message in transforms_]


def _rotation(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_a_planar_scene_is_the_ceiling_target_and_the_robots_camera():
    scene = replay_scene("paper", (320, 240))
    target = load_scenario("paper").target
    np.testing.assert_array_equal(scene.markers[:, :2], target.markers_xy)
    assert set(scene.markers[:, 2]) == {target.ceiling_height}
    assert scene.camera_height == robot.camera_height() and scene.marker_radius == target.marker_radius
    assert (scene.intrinsics.width, scene.intrinsics.height) == (320, 240)
    poses = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, -0.6]])
    np.testing.assert_array_equal(scene.camera_positions(poses), [[0.1, 0.2, scene.camera_height],
                                                                  [0.4, 0.5, scene.camera_height]])


def test_planar_frames_put_the_markers_where_the_target_geometry_does():
    scene = replay_scene("paper", (320, 240))
    pose = np.array([0.2, -0.1, 0.7])
    base, camera = _decoded(transforms(scene, pose, STAMP))
    assert (base.parent_frame_id, base.child_frame_id, camera.child_frame_id) == ("world", "base_link", "camera")
    R = _rotation(base.rotation)
    t = np.array([base.translation.x, base.translation.y, camera.translation.z])
    in_camera = (scene.markers - t) @ R  # R^T (p - t), the camera frame being base_link raised
    target = load_scenario("paper").target
    np.testing.assert_allclose(in_camera, camera_frame_points(pose, target, scene.camera_height), atol=1e-12)


def test_a_free_camera_is_placed_by_its_pose_vector():
    scene = replay_scene("visp_tutorial", (640, 480))
    assert scene.camera_height is None
    np.testing.assert_array_equal(scene.markers, load_scenario("visp_tutorial").points)
    pose = np.array([0.1, -0.2, -0.9, 0.3, -0.2, 0.8])
    (only,) = _decoded(transforms(scene, pose, STAMP))
    assert (only.parent_frame_id, only.child_frame_id) == ("world", "camera")
    np.testing.assert_allclose(_rotation(only.rotation), rotation_from_thetau(pose[3:]), atol=1e-12)
    np.testing.assert_allclose(scene.camera_positions(pose[None]), pose[None, :3])


def test_an_image_size_the_simulator_rejects_is_rejected():
    with pytest.raises(ValueError, match="width"):
        replay_scene("paper", (8, 240))
