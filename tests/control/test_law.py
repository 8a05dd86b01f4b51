"""The servo law of eq. 3 against an explicit numpy pseudo-inverse, its batching, and the
first-order decrease of the error it promises."""

import math

import numpy as np
import pytest

from vbc_trl.control.interaction import interaction_matrix
from vbc_trl.control.law import control_law
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.motion import integrate_twist
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.target import camera_frame_points

SCENARIO = load_scenario("paper")
TARGET = SCENARIO.target
DEPTH = TARGET.ceiling_height - camera_height()
CAMERA = CameraModel(width=320, height=240).intrinsics()

def _pose(p):
    return np.array([p[0], p[1], math.radians(p[2])])


def _features(pose):
    return CAMERA.project(camera_frame_points(pose, TARGET, camera_height()))


S_STAR = _features(_pose((0.463, 0.593, 37.8)))
S = _features(_pose((0.0289, 0.062, 0.07)))
GAIN = 0.35


def _explicit_twist(x, s=S, s_star=S_STAR, gain=GAIN, depth=DEPTH):
    """Eq. 3 written out: the mixed matrix built row by row, numpy's pinv."""

    def matrix(points):
        rows = []
        for u, v in points:
            rows.append([-CAMERA.fx / depth, 0.0, CAMERA.fx / CAMERA.fy * (v - CAMERA.cy)])
            rows.append([0.0, -CAMERA.fy / depth, -CAMERA.fy / CAMERA.fx * (u - CAMERA.cx)])
        return np.array(rows)

    J = x * matrix(s) + (1 - x) * matrix(s_star)
    return -gain * np.linalg.pinv(J) @ (s - s_star).ravel()


@pytest.mark.parametrize("x", [1.0, 0.0, 0.5, 0.3])
def test_control_law_is_pinv_of_the_mixed_matrix(x):
    v = control_law(S, S_STAR, DEPTH, CAMERA, x, GAIN)
    np.testing.assert_allclose(v, _explicit_twist(x), rtol=1e-10, atol=1e-14)


def test_current_and_desired_differ():
    v_current = control_law(S, S_STAR, DEPTH, CAMERA, 1.0, GAIN)
    v_desired = control_law(S, S_STAR, DEPTH, CAMERA, 0.0, GAIN)
    assert np.abs(v_current - v_desired).max() > 1e-3


def test_mean_is_pinv_of_the_averaged_matrix_not_the_average_of_pinvs():
    L = interaction_matrix(S, DEPTH, CAMERA)
    L_star = interaction_matrix(S_STAR, DEPTH, CAMERA)
    e = (S - S_STAR).ravel()
    pinv_of_mean = -GAIN * np.linalg.pinv((L + L_star) / 2) @ e
    mean_of_pinvs = -GAIN * (np.linalg.pinv(L) + np.linalg.pinv(L_star)) / 2 @ e
    assert np.abs(pinv_of_mean - mean_of_pinvs).max() > 1e-3 * np.abs(pinv_of_mean).max()
    v = control_law(S, S_STAR, DEPTH, CAMERA, 0.5, GAIN)
    np.testing.assert_allclose(v, pinv_of_mean, rtol=1e-10)
    assert np.abs(v - mean_of_pinvs).max() > 1e-3 * np.abs(v).max()


def test_control_law_batches_x_and_gain():
    s = np.stack([S, S, S])
    v = control_law(
        s, S_STAR, DEPTH, CAMERA, np.array([1.0, 0.0, 0.5]), np.array([0.35, 0.35, 1.0])
    )
    np.testing.assert_allclose(v[0], _explicit_twist(1.0), rtol=1e-10)
    np.testing.assert_allclose(v[1], _explicit_twist(0.0), rtol=1e-10)
    np.testing.assert_allclose(v[2], _explicit_twist(0.5, gain=1.0), rtol=1e-10)


def test_twist_drives_the_error_down_first_order():
    """An exact case: the desired features are those of a pose reached by a body twist, so
    e lies in the range of the full-rank 6x3 L and L @ v = -gain * e holds (x = 1)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        s = CAMERA.project(np.column_stack([rng.uniform(-0.5, 0.5, (3, 2)), np.full(3, DEPTH)]))
        L = interaction_matrix(s, DEPTH, CAMERA)
        e = L @ rng.normal(size=3)  # in the column space of L: the system is consistent
        s_star = s - e.reshape(-1, 2)
        v = control_law(s, s_star, DEPTH, CAMERA, 1.0, 0.7)
        np.testing.assert_allclose(L @ v, -0.7 * e, rtol=1e-9, atol=1e-9 * np.abs(e).max())
    # and on the paper's task, a small step along v reduces |e| for every mix
    for x in (0.0, 0.5, 1.0):
        v = control_law(S, S_STAR, DEPTH, CAMERA, x, GAIN)
        pose = integrate_twist(_pose((0.0289, 0.062, 0.07))[None], v[None], 0.1, 4)[0]
        assert np.linalg.norm(_features(pose) - S_STAR) < np.linalg.norm(S - S_STAR)


@pytest.mark.parametrize("x", [-0.1, 1.1, float("nan")])
def test_bad_mix_raises_naming_the_value(x):
    with pytest.raises(ValueError, match=r"x=.*" + ("nan" if math.isnan(x) else str(x))):
        control_law(S, S_STAR, DEPTH, CAMERA, x, GAIN)


def test_negative_gain_raises_naming_the_value():
    with pytest.raises(ValueError, match=r"gain=-0\.2"):
        control_law(S, S_STAR, DEPTH, CAMERA, 0.5, -0.2)
