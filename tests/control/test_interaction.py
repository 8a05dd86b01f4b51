"""The planar interaction matrix against finite differences of the simulator's own features,
analytic and rendered, and its layout written out by hand."""

import math

import numpy as np
import pytest

from vbc_trl.control.interaction import interaction_matrix, point_interaction_matrix
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor
from vbc_trl.sim.motion import integrate_twist
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.scene import PyBulletScene
from vbc_trl.sim.target import MARKER_COLOURS, camera_frame_points

SCENARIO = load_scenario("paper")
TARGET = SCENARIO.target
DEPTH = TARGET.ceiling_height - camera_height()
CAMERA = CameraModel(width=320, height=240).intrinsics()

# Poses under the target, including large yaw (degrees), all seeing the four markers.
POSES = [
    (0.0289, 0.062, 0.07),
    (0.463, 0.593, 37.8),
    (0.246, 0.3275, 0.0),
    (0.20, 0.30, 90.0),
    (0.30, 0.35, -135.0),
    (0.25, 0.32, 179.0),
]
TWISTS = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.3, -0.5, 0.7)]


def _pose(p):
    return np.array([p[0], p[1], math.radians(p[2])])


def _features(pose):
    return CAMERA.project(camera_frame_points(pose, TARGET, camera_height()))


@pytest.mark.parametrize("pose_deg", POSES)
@pytest.mark.parametrize("twist", TWISTS)
def test_interaction_matrix_is_the_derivative_of_the_projected_features(pose_deg, twist):
    pose = _pose(pose_deg)[None]
    v = np.array(twist)[None]
    dt = 1e-5
    s = _features(pose[0])
    assert CAMERA.contains(s, margin=5).all()
    s_plus = _features(integrate_twist(pose, v, dt, 1)[0])
    s_minus = _features(integrate_twist(pose, -v, dt, 1)[0])
    numeric = ((s_plus - s_minus) / (2 * dt)).ravel()
    analytic = interaction_matrix(s, DEPTH, CAMERA) @ v[0]
    scale = np.abs(analytic).max()
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-5 * scale)


def test_interaction_matrix_predicts_rendered_centroids():
    """The same derivative measured on PyBullet images (OpenCV centroids) at one pose, with a
    motion of several pixels so that the centroids' ~0.1 px error stays small."""
    camera_model = CameraModel(width=320, height=240)
    scene = PyBulletScene(TARGET, camera_model)
    extractor = ContourExtractor(MARKER_COLOURS)
    try:
        pose = _pose((0.20, 0.30, 30.0))[None]
        s0 = scene.render(pose[0])
        s = extractor.extract(*s0).s
        for twist in TWISTS:
            v = np.array(twist)[None]
            dt = 0.1  # 10 cm or 5.7 deg each way: several pixels
            f_plus = extractor.extract(*scene.render(integrate_twist(pose, v, dt, 1)[0]))
            f_minus = extractor.extract(*scene.render(integrate_twist(pose, -v, dt, 1)[0]))
            assert f_plus.found.all() and f_minus.found.all()
            delta = (f_plus.s - f_minus.s).ravel()
            predicted = interaction_matrix(s, DEPTH, CAMERA) @ v[0] * 2 * dt
            assert np.abs(predicted).max() > 5.0  # a motion well above the centroid noise
            np.testing.assert_allclose(delta, predicted, atol=0.3)
    finally:
        scene.close()


def test_interaction_matrix_layout_and_signs():
    s = np.array([[CAMERA.cx + 10.0, CAMERA.cy - 20.0]])
    L = interaction_matrix(s, 2.0, CAMERA)
    fx, fy = CAMERA.fx, CAMERA.fy
    expected = np.array([[-fx / 2.0, 0.0, (fx / fy) * -20.0], [0.0, -fy / 2.0, -(fy / fx) * 10.0]])
    np.testing.assert_allclose(L, expected, rtol=1e-12)
    batch = interaction_matrix(np.stack([s, s + 1.0]), np.array([[2.0], [1.0]]), CAMERA)
    assert batch.shape == (2, 2, 3)
    np.testing.assert_allclose(batch[0], expected)


def test_planar_matrix_is_the_6dof_one_restricted_to_its_three_columns():
    """The upward camera's frame is the robot's: the robot twist (vx, vy, wz) is the camera
    twist (vx, vy, 0, 0, 0, wz), and pixels are ``f`` times normalised coordinates."""
    rng = np.random.default_rng(5)
    s = CAMERA.project(np.column_stack([rng.uniform(-0.5, 0.5, (4, 2)), np.full(4, DEPTH)]))
    xy = np.stack(((s[:, 0] - CAMERA.cx) / CAMERA.fx, (s[:, 1] - CAMERA.cy) / CAMERA.fy), -1)
    L6 = point_interaction_matrix(xy, DEPTH)
    scale = np.tile([CAMERA.fx, CAMERA.fy], 4)[:, None]
    np.testing.assert_allclose(interaction_matrix(s, DEPTH, CAMERA), scale * L6[:, [0, 1, 5]], rtol=1e-12)
