"""Comparing methods with reproducible bootstrap intervals.

The bootstrap is TorchRL's percentile bootstrap (``torchrl.collectors.bootstrap_estimate``)
driven by a ``torch.Generator`` seeded with the caller's seed, so every interval is
reproducible; ``paired_difference`` compares two methods run from the same starts. An
interval from fewer than ``MIN_CI_SAMPLES`` values is marked ``ci_small_sample``: a percentile
bootstrap of a handful of values is too narrow to trust, and tables flag it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

CONFIDENCE = 0.95
NUM_RESAMPLES = 1000
#: The fewest values whose interval the tables print without a warning.
MIN_CI_SAMPLES = 10


def small_sample(count: int) -> bool:
    """Whether an interval over ``count`` values is too small a sample to trust: fewer than
    ``MIN_CI_SAMPLES``."""
    return int(count) < MIN_CI_SAMPLES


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
    score 0.5), the number of ``pairs`` used and ``ci_small_sample`` (``small_sample(pairs)``).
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
        "ci_small_sample": small_sample(a.size),
    }



def pareto_front(points: np.ndarray) -> np.ndarray:
    """The indices of the points ``(n, 2)`` no other point beats in both coordinates (both
    minimised), in order of the first."""
    points = np.asarray(points, dtype=np.float64)
    order = np.lexsort((points[:, 1], points[:, 0]))
    front, best = [], np.inf
    for i in order:
        if points[i, 1] < best:
            front.append(int(i))
            best = points[i, 1]
    return np.asarray(front, dtype=np.int64)


def hypervolume(points: np.ndarray, reference) -> float:
    """The area the points ``(n, 2)`` dominate up to ``reference`` (both coordinates
    minimised): the larger, the better the front."""
    points = np.asarray(points, dtype=np.float64)
    points = points[np.all(np.isfinite(points), axis=1) & np.all(points < reference, axis=1)]
    if not len(points):
        return 0.0
    front = points[pareto_front(points)]
    xs = np.append(front[1:, 0], reference[0])
    return float(np.sum((xs - front[:, 0]) * (reference[1] - front[:, 1])))


def frontier(summaries: Mapping[str, dict], families: Mapping[str, Mapping[str, str]],
             reference: Sequence[float] | None = None) -> dict:
    """Each family's front in (mean cycles, mean fluctuation) and its hypervolume, all against
    one reference point: ``reference``, by default 1.1 times the largest of each over the
    points of every family. Only members that converged in every episode count (a mean over
    the converged episodes of one that lost some would flatter it); the others are listed as
    ``excluded``."""
    def point(method):
        s = summaries[method]
        return [s["cycles_mean"], s["fluctuation_mean"]] if s["success_rate"] == 1.0 else [np.nan, np.nan]

    points = {f: np.array([point(m) for m in members.values()]) for f, members in families.items()}
    if reference is None:
        every = np.concatenate(list(points.values()))
        every = every[np.all(np.isfinite(every), axis=1)]
        reference = (1.1 * every.max(axis=0)).tolist() if len(every) else [np.nan, np.nan]
    reference = [float(x) for x in reference]
    out = {"reference": reference, "families": {}}
    for family, p in points.items():
        labels = list(families[family])
        finite = np.flatnonzero(np.all(np.isfinite(p), axis=1))
        front = finite[pareto_front(p[finite])] if len(finite) else []
        out["families"][family] = {"front": [labels[i] for i in front],
                                   "hypervolume": hypervolume(p, np.asarray(reference)),
                                   "excluded": [labels[i] for i in range(len(p)) if not np.isfinite(p[i]).all()]}
    return out
