"""The ceiling target: the square's marker order, the board around it, and marker positions
in the camera frame against a rotation written out by hand."""

import math

import numpy as np
import pytest

from vbc_trl.sim.target import board_half_extents, camera_frame_points, square_target


def test_square_target_is_counter_clockwise_from_the_minus_minus_corner():
    t = square_target([1.0, 2.0], 0.4, 0.05, 2.5)
    np.testing.assert_allclose(t.markers_xy, [[0.8, 1.8], [1.2, 1.8], [1.2, 2.2], [0.8, 2.2]])
    assert t.num_markers == 4 and t.ceiling_height == 2.5
    np.testing.assert_allclose(board_half_extents(t), [0.2 + 0.2, 0.2 + 0.2])


@pytest.mark.parametrize("yaw_deg", [0.0, 30.0, -120.0, 180.0])
def test_camera_frame_points_rotate_the_world_into_the_robot_frame(yaw_deg):
    t = square_target([0.3, 0.4], 0.3, 0.05, 2.25)
    pose = np.array([0.1, -0.2, math.radians(yaw_deg)])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    world_to_robot = np.array([[c, s], [-s, c]])  # R(yaw)^T
    expected_xy = (t.markers_xy - pose[:2]) @ world_to_robot.T
    points = camera_frame_points(pose, t, 0.25)
    np.testing.assert_allclose(points[:, :2], expected_xy, atol=1e-12)
    np.testing.assert_allclose(points[:, 2], 2.0)
    batch = camera_frame_points(np.stack([pose, pose]), t, 0.25)
    assert batch.shape == (2, 4, 3)
