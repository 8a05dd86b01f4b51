"""The free camera: a constant twist moves the camera along the exponential map (so the
target points move as the 6-DOF interaction matrix predicts, to first order), and ViSP's
saturation scales the whole twist."""

import numpy as np
import pytest

from vbc_trl.control.interaction import point_interaction_matrix
from vbc_trl.sim.free_camera import FreeCameraMotion, points_in_camera, saturate_whole
from vbc_trl.sim.se3 import exp_twist, homogeneous

POINTS = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])
#: a camera 0.8 m in front of the target, looking at it (z towards the target), a little rotated
START = np.array([0.05, -0.02, -0.8, 0.1, -0.05, 0.3])


def test_advance_composes_the_exponential_map():
    motion = FreeCameraMotion(2, 0.04, POINTS)
    motion.place(np.arange(2), np.stack([START, START]))
    v = np.array([[0.1, -0.05, 0.2, 0.3, -0.1, 0.5], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    poses = motion.advance(v)
    expected = homogeneous(START) @ exp_twist(v[0], 0.04)
    np.testing.assert_allclose(motion.wMc[0], expected, atol=1e-14)
    np.testing.assert_allclose(poses[1], START, atol=1e-12)
    np.testing.assert_allclose(motion.camera_points([0]), points_in_camera(expected, POINTS)[None])


def test_points_move_as_the_interaction_matrix_says():
    """Finite differences of the normalised projections under small motions along each
    twist component match ``point_interaction_matrix`` column by column."""
    wMc = homogeneous(START)
    p = points_in_camera(wMc, POINTS)
    xy, Z = p[:, :2] / p[:, 2:], p[:, 2]
    L = point_interaction_matrix(xy, Z)
    h = 1e-6
    for k in range(6):
        v = np.zeros(6)
        v[k] = 1.0
        q = [points_in_camera(wMc @ exp_twist(sign * v, h), POINTS) for sign in (1.0, -1.0)]
        numeric = ((q[0][:, :2] / q[0][:, 2:]) - (q[1][:, :2] / q[1][:, 2:])).ravel() / (2 * h)
        np.testing.assert_allclose(L[:, k], numeric, rtol=1e-6, atol=1e-8)


def test_saturation_scales_the_whole_twist():
    v = np.array([[0.5, 0.0, 2.0, 0.0, 0.0, 0.1], [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]])
    out = saturate_whole(v, 1.0, np.pi / 2)
    np.testing.assert_allclose(out[0], v[0] / 2.0)  # vz = 2 m/s is twice the 1 m/s limit
    np.testing.assert_array_equal(out[1], v[1])
    assert saturate_whole(np.array([[0.0, 0, 0, 0, 0, 3.0]]), 1.0, 1.5)[0, 5] == pytest.approx(1.5)
