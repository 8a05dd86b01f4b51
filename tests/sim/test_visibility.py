"""Whether a start sees the target: the margin test against a hand projection, and the
simulator's refusal of a start that does not, in words."""

import math

import numpy as np
import pytest

from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.simulator import make_sim
from vbc_trl.sim.target import camera_frame_points
from vbc_trl.sim.visibility import StartNotVisibleError, describe_start, visible_with_margin

SMALL = dict(width=160, height=120)


def test_start_not_visible_raises_naming_the_pose():
    sim = make_sim("paper", "analytic", **SMALL)
    with pytest.raises(StartNotVisibleError, match=r"x=3\.0000 m, y=-1\.5000 m, yaw=45\.00 deg"):
        sim.reset(starts=np.array([[3.0, -1.5, math.radians(45.0)]]))
    assert issubclass(StartNotVisibleError, ValueError)


def test_visibility_is_the_projection_with_the_marker_radius_and_margin():
    """A start is visible exactly when every marker centre lies ``radius + margin`` px inside
    the image, computed here from the scenario's geometry by hand."""
    sim = make_sim("random", "analytic", **SMALL)
    rng = np.random.default_rng(0)
    poses = rng.uniform([-1.0, -1.0, -math.pi], [1.5, 1.5, math.pi], size=(400, 3))
    target, k = sim.scenario.target, sim.camera
    z = target.ceiling_height - camera_height()
    radius = target.marker_radius * k.fx / z
    s = k.project(camera_frame_points(poses, target, camera_height()))
    inside = radius + sim.config.start_margin_px
    expected = ((s[..., 0] >= -0.5 + inside) & (s[..., 0] <= k.width - 0.5 - inside)
                & (s[..., 1] >= -0.5 + inside) & (s[..., 1] <= k.height - 0.5 - inside)).all(-1)
    assert 0 < expected.sum() < len(poses)  # both kinds present
    points = camera_frame_points(poses, target, camera_height())
    np.testing.assert_array_equal(visible_with_margin(points, target.marker_radius, k, sim.config.start_margin_px), expected)
    np.testing.assert_array_equal(sim.visible_with_margin(poses), expected)


def test_free_camera_start_is_described_by_translation_and_theta_u():
    pose = np.array([0.15, -0.1, 1.0, math.radians(10.0), math.radians(-10.0), math.radians(50.0)])
    assert describe_start(pose) == "start pose (t=(0.1500, -0.1000, 1.0000) m, theta-u=(10.00, -10.00, 50.00) deg)"
