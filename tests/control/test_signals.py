"""Eq. 15 and eq. 17 against hand computations on small arrays, the lost-marker rules, and
the previous-cycle state across partial resets."""

import math

import numpy as np
import pytest

from vbc_trl.control.signals import ServoSignals, mean_feature_error, norm_or_zero

S_STAR = np.array([[10.0, 20.0], [30.0, 40.0]])
SIZE = (64, 48)


def test_mean_error_over_the_found_markers_normalised_by_the_image():
    s = np.array([[[12.0, 23.0], [34.0, 45.0]], [[12.0, 23.0], [np.nan, np.nan]], [[0.0, 0.0], [0.0, 0.0]]])
    found = np.array([[True, True], [True, False], [False, False]])
    e = mean_feature_error(s, found, S_STAR, np.array(SIZE, float))
    np.testing.assert_allclose(e[0], [3.0 / 64, 4.0 / 48])
    np.testing.assert_allclose(e[1], [2.0 / 64, 3.0 / 48])
    np.testing.assert_array_equal(e[2], [0.0, 0.0])  # nothing found: zero, not NaN


def test_a_found_marker_without_a_measurement_is_left_out():
    """With latency the newest image can find a marker whose delayed measurement is still the
    NaN of its loss (a robot stepped on after its episode ended): the mean is over the
    markers that have a number, never NaN."""
    s = np.array([[[12.0, 23.0], [np.nan, np.nan]], [[np.nan, np.nan], [np.nan, np.nan]]])
    e = mean_feature_error(s, np.ones((2, 2), bool), S_STAR, np.array(SIZE, float))
    np.testing.assert_allclose(e[0], [2.0 / 64, 3.0 / 48])
    np.testing.assert_array_equal(e[1], [0.0, 0.0])


def test_eq_15_and_eq_17_over_two_cycles():
    signals = ServoSignals(S_STAR, SIZE, 0.1, reward_scale=10.0, failure_reward=-10.0)
    s0 = S_STAR + np.array([[4.0, 3.0], [0.0, 5.0]])
    obs0 = signals.reset(s0[None], np.ones((1, 2), bool), np.array([True]))
    e0 = np.array([2.0 / 64, 4.0 / 48])
    np.testing.assert_allclose(obs0, [[e0[0], 0.0, e0[1], 0.0]])
    s1 = S_STAR + np.array([[1.0, 0.0], [0.0, 2.0]])
    obs1, reward = signals.step(s1[None], np.ones((1, 2), bool), np.array([False]))
    e1 = np.array([0.5 / 64, 1.0 / 48])
    np.testing.assert_allclose(obs1, [[e1[0], (e1[0] - e0[0]) / 0.1, e1[1], (e1[1] - e0[1]) / 0.1]])
    # eq. 17: -R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)
    errors = 1.0 + 2.0
    rates = math.hypot(3.0, 3.0) / 0.1 + 3.0 / 0.1
    assert reward[0] == pytest.approx(-5.0 * (errors + rates) / (2 * math.hypot(*SIZE)))
    _, failed = signals.step(s1[None], np.ones((1, 2), bool), np.array([True]))
    assert failed.tolist() == [-10.0]


def test_partial_reset_restarts_only_the_reset_robots_rate():
    signals = ServoSignals(S_STAR, SIZE, 0.1)
    s = np.stack([S_STAR + 2.0, S_STAR + 4.0])
    found = np.ones((2, 2), bool)
    signals.reset(s, found, np.array([True, True]))
    signals.step(s + 1.0, found, np.array([False, False]))
    signals.reset(s, found, np.array([False, True]))  # robot 1 starts over at s[1]
    obs, _ = signals.step(s + 1.0, found, np.array([False, False]))
    assert obs[0, 1] == 0.0  # robot 0 did not move since its last step
    assert obs[1, 1] == pytest.approx((1.0 / 64) / 0.1)  # robot 1 moved 1 px from its reset


def test_a_lost_markers_nan_adds_nothing():
    np.testing.assert_array_equal(norm_or_zero(np.array([[3.0, 4.0], [np.nan, np.nan]])), [5.0, 0.0])
