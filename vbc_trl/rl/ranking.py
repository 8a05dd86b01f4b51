"""How a training run ranks its checkpoints, by the metrics each was saved with: the rule the
run's checkpoint writer keeps its best by (``vbc_trl.rl.training.CheckpointWriter``) and the
run browser finds it again by from the run's log (``vbc_trl.runs.browser``). The standard
library only, so the browser ranks without loading torch."""

from __future__ import annotations

import math
from collections.abc import Mapping

#: How a run ranks its checkpoints, by the metrics each one was saved with, in order of
#: precedence (+1: higher is better, -1: lower): by the evaluation when the run evaluates
#: (``eval.every`` > 0), by the training return otherwise.
BEST_BY = {"eval": (("eval/success_rate", 1), ("eval/cycles_mean", -1)),
           "train": (("train/return", 1),)}


def ranking_of(config: Mapping) -> tuple:
    """The ranking (``BEST_BY``) of a run of ``config``: by the evaluation when
    ``eval.every`` is above 0."""
    return BEST_BY["eval" if int(config["eval"]["every"]) else "train"]


def checkpoint_score(metrics: Mapping, ranking: tuple) -> tuple[float, ...] | None:
    """``metrics`` as a tuple that compares as ``ranking`` ranks them (a missing or NaN
    value after the first counts as the worst); ``None`` when the first is missing or NaN
    (an epoch not evaluated, or one in which no episode ended)."""
    values = [float(metrics.get(key, math.nan)) for key, _ in ranking]
    if not math.isfinite(values[0]):
        return None
    return tuple(sign * v if math.isfinite(v) else -math.inf for v, (_, sign) in zip(values, ranking, strict=True))
