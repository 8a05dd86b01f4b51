"""Episode metrics against hand computations, and a method's summary."""

from __future__ import annotations

import math

import numpy as np
import pytest
from factories import make_record

from vbc_trl.control.record import EpisodeRecord
from vbc_trl.evaluation.metrics import (
    convergence_cycles,
    episode_metrics,
    final_error_px,
    image_path_deviation,
    path_length_ratio,
    summarise,
    velocity_fluctuation,
)


def hand_record(**overrides) -> EpisodeRecord:
    """Three cycles worked out by hand in the tests below.

    Marker 0 moves straight onto its goal (deviation 0). Marker 1 goes up then right, an L,
    while its straight path runs from (0, 0) to its goal (4, 3), a segment of length 5; the
    distances of (0, 0), (0, 1.5), (0, 3), (4, 3) from it are 0, |0*3 - 1.5*4| / 5 = 1.2,
    |0*3 - 3*4| / 5 = 2.4 and 0, mean 0.9.
    """
    fields = {
        "s": [
            [[0.0, 0.0], [0.0, 0.0]],
            [[1.0, 0.0], [0.0, 1.5]],
            [[2.0, 0.0], [0.0, 3.0]],
            [[3.0, 0.0], [4.0, 3.0]],
        ],
        "s_star": [[3.0, 0.0], [4.0, 3.0]],
        "twist": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0]],
        "pose": [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 0.1]],
        "start_pose": [0.0, 0.0, 0.0],
        "goal_pose": [3.0, 4.0, 0.1],
        "error_px": [2.5, 1.8, 1.5, 0.5],
    }
    fields.update(overrides)
    return make_record(3, **fields)


def test_velocity_fluctuation_sums_l1_changes():
    # |[1,0,0] - [0,0,0]|_1 + |[1,2,0] - [1,0,0]|_1 = 1 + 2
    assert velocity_fluctuation(hand_record()) == 3.0


def test_image_path_deviation_straight_and_l_shaped():
    assert image_path_deviation(hand_record()) == pytest.approx((0.0 + 0.9) / 2)
    straight_only = hand_record(found=[[True, False]] * 4)
    assert image_path_deviation(straight_only) == 0.0


def test_image_path_deviation_skips_cycles_a_marker_was_lost():
    found = np.ones((4, 2), dtype=bool)
    found[1, 1] = False  # (0, 1.5) unseen: marker 1 averages 0, 2.4, 0
    assert image_path_deviation(hand_record(found=found)) == pytest.approx((0.0 + 0.8) / 2)


def test_image_path_deviation_measures_past_the_goal_from_the_goal():
    s = [[[0.0, 0.0]], [[6.0, 0.0]], [[7.0, 0.0]], [[3.0, 4.0]]]  # goal (3, 0)
    record = hand_record(s=s, s_star=[[3.0, 0.0]], found=np.ones((4, 1), dtype=bool))
    assert image_path_deviation(record) == pytest.approx((0.0 + 3.0 + 4.0 + 4.0) / 4)


def test_path_length_ratio_and_final_error():
    record = hand_record()
    assert path_length_ratio(record) == pytest.approx((3.0 + 4.0 + 0.0) / 5.0)
    assert final_error_px(record) == 0.5
    assert math.isnan(path_length_ratio(hand_record(goal_pose=[0.0, 0.0, 1.0])))


def test_convergence_cycles_only_on_success():
    assert convergence_cycles(hand_record()) == 3.0
    assert math.isnan(convergence_cycles(hand_record(success=False, lost=True)))


def test_episode_metrics_collects_everything():
    metrics = episode_metrics(hand_record())
    assert metrics == {
        "method": "A",
        "success": True,
        "lost": False,
        "truncated": False,
        "cycles": 3,
        "convergence_cycles": 3.0,
        "final_error_px": 0.5,
        "velocity_fluctuation": 3.0,
        "image_path_deviation": pytest.approx(0.45),
        "path_length_ratio": pytest.approx(1.4),
        "border_margin_px": 0.5,  # marker 1 starts at (0, 0): half a pixel from the corner
    }


def test_summarise_over_successful_episodes():
    records = [make_record(T) for T in (3, 4, 5)] + [make_record(2, success=False, lost=True)]
    summary = summarise(records, seed=1)
    assert summary["method"] == "A"
    assert summary["episodes"] == 4
    assert summary["success_rate"] == 0.75
    assert summary["target_losses"] == 1
    assert summary["cycles_mean"] == 4.0
    assert summary["cycles_median"] == 4.0
    assert summary["cycles_std"] == pytest.approx(1.0)
    assert summary["cycles_ci_low"] <= 4.0 <= summary["cycles_ci_high"]
    assert summary["fluctuation_mean"] == 0.0
    assert summary["final_error_mean"] == 0.0
    assert summary["deviation_mean"] == pytest.approx(0.0, abs=1e-12)
    assert summary["path_ratio_mean"] == pytest.approx(1.0)
    assert summarise(records, seed=1) == summary


def test_summarise_rejects_mixed_methods():
    with pytest.raises(ValueError, match="one method"):
        summarise([make_record(method="A"), make_record(method="B")], seed=0)
