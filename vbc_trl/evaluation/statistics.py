"""Comparing methods with reproducible bootstrap intervals.

The bootstrap is TorchRL's percentile bootstrap (``torchrl.collectors.bootstrap_estimate``)
driven by a ``torch.Generator`` seeded with the caller's seed, so every interval is
reproducible; ``paired_difference`` compares two methods run from the same starts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CONFIDENCE = 0.95
NUM_RESAMPLES = 1000


def bootstrap_mean_ci(
    values: Sequence[float] | np.ndarray, seed: int
) -> tuple[float, float, float]:
    """Mean of ``values`` and its percentile-bootstrap ``CONFIDENCE`` interval.

    Reproducible: the resamples come from a ``torch.Generator`` seeded with ``seed``. One value
    gives a zero-width interval; no values give NaNs. TorchRL resamples in torch's default
    dtype (float32 unless changed), ample for cycle counts; the mean itself is float64.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan"), float("nan"), float("nan")
    import torch  # imported here: per-episode metrics need no torch, only intervals do
    from torchrl.collectors import bootstrap_estimate

    result = bootstrap_estimate(
        torch.as_tensor(values),
        statistic="mean",
        confidence=CONFIDENCE,
        num_resamples=NUM_RESAMPLES,
        generator=torch.Generator().manual_seed(seed),
    )
    return float(values.mean()), float(result["ci_low"]), float(result["ci_high"])


def paired_difference(
    a_values: Sequence[float] | np.ndarray, b_values: Sequence[float] | np.ndarray, seed: int
) -> dict:
    """Compare the convergence cycles of methods A and B run from the same starts.

    ``a_values[k]`` and ``b_values[k]`` are the cycles from start ``k`` (NaN where the method
    failed); only pairs where both succeeded count. Returns the mean of ``a - b`` (negative:
    A converges faster) with its bootstrap interval, ``prob_improvement``, the fraction of
    pairs where A needs fewer cycles than B with ties counting one half (so identical methods
    score 0.5), and the number of ``pairs`` used.
    """
    a = np.asarray(a_values, dtype=np.float64)
    b = np.asarray(b_values, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(
            f"a_values and b_values must be 1-D of one length, got {a.shape}, {b.shape}"
        )
    both = np.isfinite(a) & np.isfinite(b)
    a, b = a[both], b[both]
    mean, ci_low, ci_high = bootstrap_mean_ci(a - b, seed)
    wins = np.mean((a < b) + 0.5 * (a == b)) if a.size else float("nan")
    return {
        "mean": mean,
        "ci_low": ci_low,
        "ci_high": ci_high,
        "prob_improvement": float(wins),
        "pairs": int(a.size),
    }
