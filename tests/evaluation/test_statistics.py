"""Bootstrap intervals and paired differences: reproducible from the seed, and equal to what
the definitions give on small hand-made samples."""

import math

import numpy as np
import pytest

from vbc_trl.evaluation.statistics import (
    MIN_CI_SAMPLES,
    bootstrap_mean_ci,
    paired_difference,
    small_sample,
)


def test_bootstrap_ci_contains_mean_and_is_reproducible():
    values = [3.0, 5.0, 4.0, 9.0, 1.0, 7.0]
    mean, low, high = bootstrap_mean_ci(values, seed=7)
    assert mean == pytest.approx(29.0 / 6.0)
    assert low < mean < high
    assert bootstrap_mean_ci(values, seed=7) == (mean, low, high)
    assert bootstrap_mean_ci([4.0], seed=0) == (4.0, 4.0, 4.0)
    assert all(math.isnan(v) for v in bootstrap_mean_ci([], seed=0))


def test_paired_difference_of_identical_methods_is_zero_with_even_odds():
    cycles = [92.0, 100.0, 87.0, 95.0]
    result = paired_difference(cycles, cycles, seed=0)
    assert result == {
        "mean": 0.0,
        "ci_low": 0.0,
        "ci_high": 0.0,
        "prob_improvement": 0.5,
        "pairs": 4,
        "ci_small_sample": True,
    }


def test_paired_difference_uses_pairs_where_both_succeeded():
    a = [90.0, 98.0, np.nan, 85.0, 80.0]
    b = [92.0, 100.0, 111.0, np.nan, 83.0]
    result = paired_difference(a, b, seed=3)
    assert result["pairs"] == 3
    assert result["mean"] == pytest.approx(-7.0 / 3.0)
    assert result["ci_low"] <= result["mean"] <= result["ci_high"] < 0.0
    assert result["prob_improvement"] == 1.0
    assert paired_difference(a, b, seed=3) == result


def test_bootstrap_interval_matches_a_numpy_percentile_bootstrap():
    """Another code path: numpy resampling with its own generator. The two intervals are of
    different draws, so they agree to the Monte Carlo error of 1000 resamples."""
    rng = np.random.default_rng(0)
    values = rng.normal(100.0, 10.0, size=50)
    mean, low, high = bootstrap_mean_ci(values, seed=1)
    means = values[rng.integers(0, len(values), size=(20000, len(values)))].mean(axis=1)
    ref_low, ref_high = np.percentile(means, [2.5, 97.5])
    assert mean == pytest.approx(values.mean())
    assert low == pytest.approx(ref_low, abs=0.5) and high == pytest.approx(ref_high, abs=0.5)
    assert high - low == pytest.approx(2 * 1.96 * values.std() / math.sqrt(50), rel=0.15)


def test_small_sample_is_below_min_ci_samples_pairs():
    assert small_sample(MIN_CI_SAMPLES - 1) and not small_sample(MIN_CI_SAMPLES)
    both_failed = [np.nan] * 3
    cycles = list(range(MIN_CI_SAMPLES + 3))
    result = paired_difference(cycles[:MIN_CI_SAMPLES] + both_failed, cycles[:MIN_CI_SAMPLES] + [1.0] * 3, seed=0)
    assert (result["pairs"], result["ci_small_sample"]) == (MIN_CI_SAMPLES, False)
    result = paired_difference(cycles[: MIN_CI_SAMPLES - 1] + both_failed, cycles[: MIN_CI_SAMPLES + 2], seed=0)
    assert (result["pairs"], result["ci_small_sample"]) == (MIN_CI_SAMPLES - 1, True)
