"""Scoring episodes on the paper's three objectives (short time, little fluctuation, no target
loss) plus how straight the feature and camera paths are.

Per-episode metrics come from one ``EpisodeRecord``; ``summarise`` reduces the records of one
method, with a bootstrap interval of its mean cycles (``vbc_trl.evaluation.statistics``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..control.record import EpisodeRecord
from .statistics import bootstrap_mean_ci, small_sample


def convergence_cycles(record: EpisodeRecord) -> float:
    """Control cycles to convergence, NaN if the episode did not converge."""
    return float(record.cycles) if record.success else float("nan")


def final_error_px(record: EpisodeRecord) -> float:
    """Mean feature error in pixels at the last cycle."""
    return float(record.error_px[-1])


def velocity_fluctuation(record: EpisodeRecord) -> float:
    """Sum over cycles ``t >= 1`` of ``||v_t - v_{t-1}||_1`` of the applied twist.

    The paper's "less fluctuation" objective: a smooth command accumulates little. The units
    (m/s and rad/s) are summed as they come, so compare values only between runs of one robot.
    """
    return float(np.abs(np.diff(record.twist, axis=0)).sum())


def _distance_to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance of ``points (..., 2)`` from the segment ``a -> b``."""
    ab = b - a
    length_sq = float(ab @ ab)
    t = 0.0 if length_sq == 0.0 else np.clip((points - a) @ ab / length_sq, 0.0, 1.0)
    return np.linalg.norm(points - (a + np.multiply.outer(t, ab)), axis=-1)


def image_path_deviation(record: EpisodeRecord) -> float:
    """Mean over markers of the mean distance (px) of the feature trajectory from the straight
    segment ``s_i(0) -> s*_i``, the ideal IBVS image path.

    Cycles where a marker was not found are skipped; a marker never found (or not found at
    cycle 0, so without a start) does not count. NaN if no marker counts.
    """
    visible = record.visible_features()
    per_marker = [
        np.nanmean(_distance_to_segment(visible[:, i], visible[0, i], record.s_star[i]))
        for i in range(record.num_features)
        if record.found[0, i]
    ]
    return float(np.mean(per_marker)) if per_marker else float("nan")


def path_length_ratio(record: EpisodeRecord) -> float:
    """Length of the camera's path over the straight start-goal distance: in xy for a planar
    robot, in 3-D for a free camera.

    1 is a straight drive; NaN when start and goal coincide.
    """
    k = 2 if record.pose.shape[1] == 3 else 3  # the position: planar (x, y), or 3-D
    path = np.linalg.norm(np.diff(record.pose[:, :k], axis=0), axis=-1).sum()
    straight = np.linalg.norm(record.goal_pose[:k] - record.start_pose[:k])
    return float(path / straight) if straight > 0 else float("nan")


def min_border_margin(record: EpisodeRecord) -> float:
    """The smallest distance (px) of a found marker from the image border over the episode:
    how close the controller came to losing the target."""
    width, height = record.image_size
    u, v = record.s[..., 0][record.found], record.s[..., 1][record.found]
    if not u.size:
        return float("nan")
    return float(np.min([u + 0.5, width - 0.5 - u, v + 0.5, height - 0.5 - v]))


def episode_metrics(record: EpisodeRecord) -> dict:
    """All per-episode metrics of ``record``, with its outcome flags, as one flat dict."""
    return {
        "method": record.method,
        "success": bool(record.success),
        "lost": bool(record.lost),
        "truncated": bool(record.truncated),
        "cycles": int(record.cycles),
        "convergence_cycles": convergence_cycles(record),
        "final_error_px": final_error_px(record),
        "velocity_fluctuation": velocity_fluctuation(record),
        "image_path_deviation": image_path_deviation(record),
        "path_length_ratio": path_length_ratio(record),
        "border_margin_px": min_border_margin(record),
    }


def _nanmean_or_nan(values: np.ndarray) -> float:
    """``nanmean`` without numpy's warning when every value is NaN."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def summarise(records: Sequence[EpisodeRecord], seed: int) -> dict:
    """Aggregate the episodes of one method.

    Cycle statistics (mean, sample std, median, bootstrap interval) are over the successful
    episodes only, since a failed episode has no convergence time; ``target_losses`` counts
    episodes ended by a lost marker; the other means are over all episodes, skipping NaNs.
    ``seed`` seeds the bootstrap; ``ci_small_sample`` marks a cycles interval over fewer than
    ``statistics.MIN_CI_SAMPLES`` converged episodes.
    """
    if not records:
        raise ValueError("summarise needs at least one record")
    methods = {record.method for record in records}
    if len(methods) != 1:
        raise ValueError(f"summarise expects the records of one method, got {sorted(methods)}")
    rows = [episode_metrics(record) for record in records]

    def column(name: str) -> np.ndarray:
        return np.array([row[name] for row in rows], dtype=np.float64)

    cycles = column("convergence_cycles")
    cycles = cycles[np.isfinite(cycles)]
    mean, ci_low, ci_high = bootstrap_mean_ci(cycles, seed)
    fluctuation = column("velocity_fluctuation")
    _, fluct_low, fluct_high = bootstrap_mean_ci(fluctuation[np.isfinite(fluctuation)], seed)
    return {
        "method": methods.pop(),
        "episodes": len(rows),
        "successes": int(cycles.size),
        "success_rate": cycles.size / len(rows),
        "target_losses": int(column("lost").sum()),
        "cycles_mean": mean,
        "cycles_std": float(cycles.std(ddof=1)) if cycles.size > 1 else float("nan"),
        "cycles_median": float(np.median(cycles)) if cycles.size else float("nan"),
        "cycles_ci_low": ci_low,
        "cycles_ci_high": ci_high,
        "ci_small_sample": small_sample(cycles.size),
        "final_error_mean": _nanmean_or_nan(column("final_error_px")),
        "fluctuation_mean": _nanmean_or_nan(fluctuation),
        "fluctuation_ci_low": fluct_low,
        "fluctuation_ci_high": fluct_high,
        "deviation_mean": _nanmean_or_nan(column("image_path_deviation")),
        "path_ratio_mean": _nanmean_or_nan(column("path_length_ratio")),
        "border_margin_min": float(np.nanmin(column("border_margin_px"))) if np.isfinite(column("border_margin_px")).any() else float("nan"),
    }
