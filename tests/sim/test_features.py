"""The analytic features: the pinhole projection of the marker centres, with the rendered
extractor's loss rule (a marker is lost once its disc would touch the border)."""

import numpy as np
import pytest

from vbc_trl.sim.camera import CameraIntrinsics
from vbc_trl.sim.features import AnalyticProjector

K = CameraIntrinsics(160, 120, 150.0, 150.0, 80.0, 59.0)
RADIUS_M = 0.04  # 3 px at 2 m


def test_found_markers_are_the_projection_and_their_depth():
    points = np.array([[[0.1, -0.05, 2.0], [-0.2, 0.1, 1.5]]])
    f = AnalyticProjector(K, marker_radius_m=RADIUS_M).project(points)
    assert f.found.all() and f.all_found.tolist() == [True]
    np.testing.assert_allclose(f.s, K.project(points))
    np.testing.assert_array_equal(f.depth, [[2.0, 1.5]])


@pytest.mark.parametrize("u", [-0.5 + 3.0 + 1.0, 159.5 - 3.0 - 1.0])
def test_a_marker_is_lost_once_its_disc_touches_the_border(u):
    """At ``radius + 1`` px from the edge (the disc's radius at its depth, 3 px at 2 m) it is
    still found; a hair closer it is lost, with NaN features and depth."""
    z = 2.0
    inward = 1e-6 if u < 80 else -1e-6
    for shift, found in ((inward, True), (-inward, False)):
        x = (u + shift - K.cx) * z / K.fx
        f = AnalyticProjector(K, marker_radius_m=RADIUS_M).project(np.array([[x, 0.0, z]]))
        assert f.found.tolist() == [found]
        assert np.isnan(f.s).all() == (not found) and np.isnan(f.depth).all() == (not found)


def test_points_behind_the_camera_are_lost():
    f = AnalyticProjector(K, marker_radius_m=RADIUS_M).project(np.array([[0.0, 0.0, -1.0]]))
    assert not f.found.any()
