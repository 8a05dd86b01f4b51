"""The end of a training run that finished: each run directory's final checkpoint, its state
``finished``, its learning curve, its logger closed, and its summary (where it stands, a line
each: the directory, the last metrics, the final and the best checkpoint, the logger)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from .cli import show
from .seed_runs import Run
from .session import record_state

#: The training metrics the run's summary reports (with every ``eval/`` metric of the last
#: epoch).
SUMMARY_METRICS = ("train/return", "train/success_rate", "train/episode_length")


def finish(runs: Sequence[Run], metrics: Sequence[dict]) -> list[Path]:
    """Each run's final checkpoint (of its last epoch's ``metrics``) and
    ``learning_curve.png``, its logger closed (its files complete), and its summary printed
    (``summary_lines``); the final checkpoints."""
    from ..evaluation.plots import plot_learning_curve
    from ..rl.tracking import close_logger

    finals = []
    for run, last in zip(runs, metrics, strict=True):
        final = run.checkpoints.save(run.progress, last)
        record_state(run.run_dir, "finished", checkpoint=str(final), epoch=run.progress.epoch)
        if run.progress.history:
            plot_learning_curve(run.progress.history, run.run_dir / "learning_curve.png")
        if run.logger is not None:
            close_logger(run.logger)
        show("\n".join(summary_lines(run.checkpoints, last, final, run.run_dir)))
        finals.append(final)
    return finals


def summary_lines(checkpoints, metrics: Mapping, final: Path, run_dir: Path) -> list[str]:
    """Where a finished run stands, a line each: its directory, its last epoch's metrics,
    ``final checkpoint: <path>``, the best checkpoint (by the metrics ``checkpoints`` ranks
    with) and where the logger wrote."""
    from ..rl.tracking import logger_location

    shown = [k for k in metrics if k in SUMMARY_METRICS or k.startswith("eval/")]
    ranked = ", ".join(key for key, _ in checkpoints.ranking)
    if checkpoints.best is None:
        best = f"none (no checkpoint has {ranked})"
    else:
        _, path, best_metrics = checkpoints.best
        best = f"{path} (epoch {best_metrics['epoch']}: {_values(best_metrics, [k for k, _ in checkpoints.ranking])})"
    logger_cfg = checkpoints.config["logger"]
    logged = (f"{logger_cfg['backend']}, {logger_location(logger_cfg, run_dir)}" if logger_cfg["backend"]
              else "none (logger.backend is empty)")
    return [f"run directory: {run_dir}",
            f"final metrics (epoch {metrics['epoch']}, {metrics['frames']} frames): {_values(metrics, shown)}",
            f"final checkpoint: {final}",
            f"best checkpoint: {best}",
            f"logger: {logged}"]


def _values(metrics: Mapping, keys) -> str:
    return ", ".join(f"{key} {float(metrics[key]):.4g}" for key in keys)
