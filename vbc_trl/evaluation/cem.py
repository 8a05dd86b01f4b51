"""The cross-entropy method (CEM) in a box: minimise a batched objective over points of
``[low, high]`` (one row per dimension), seeded, with nothing but numpy.

Each round samples ``population`` points from a diagonal Gaussian, clips them into the box
(so a minimum on a face, e.g. a mix of exactly 0 or 1, is reached exactly), scores them all
in one call, and refits the Gaussian to the ``elite`` best of the round's points and the
previous round's elite (the objective is deterministic, so an elite point keeps its score:
the fit never loses the best point found). The first round also scores the ``initial``
points (a grid, or the best of an earlier search), so the result is never worse than any of
them. The spread never falls below ``floor`` times the box's width, so late rounds still
explore around the mean.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: An objective: the points ``(P, d)`` and the best score so far (``None`` in the first
#: round) -> the score of each point ``(P,)``, lower is better.
Objective = Callable[[np.ndarray, float | None], np.ndarray]


@dataclass(frozen=True)
class Box:
    """The search space: ``low[k] <= z[k] <= high[k]``; the start distribution's mean and
    spread (standard deviation) per dimension."""

    low: tuple[float, ...]
    high: tuple[float, ...]
    mean: tuple[float, ...]
    spread: tuple[float, ...]

    def __post_init__(self) -> None:
        sizes = {len(self.low), len(self.high), len(self.mean), len(self.spread)}
        if len(sizes) != 1:
            raise ValueError(f"a box needs as many low, high, mean and spread values; got sizes {sorted(sizes)}")
        if not np.all(np.asarray(self.low) <= np.asarray(self.high)):
            raise ValueError(f"a box needs low <= high; got low={self.low}, high={self.high}")

    def clip(self, z: np.ndarray) -> np.ndarray:
        return np.clip(z, self.low, self.high)


def minimise(objective: Objective, box: Box, *, rounds: int, population: int, elite: int, seed: int,
             initial: np.ndarray | None = None, floor: float = 0.01) -> dict:
    """The best point CEM finds for ``objective`` in ``box`` (see the module doc):
    ``{"point": [...], "score": s, "history": [best score of each round], "evaluated": n}``.
    The same ``seed`` (and objective) gives the same result."""
    if rounds < 1 or population < 1 or not 1 <= elite <= population:
        raise ValueError(f"CEM needs rounds >= 1, population >= 1 and 1 <= elite <= population; got "
                         f"rounds={rounds}, population={population}, elite={elite}")
    rng = np.random.default_rng(seed)
    low, high = np.asarray(box.low, dtype=np.float64), np.asarray(box.high, dtype=np.float64)
    mean, std = np.asarray(box.mean, dtype=np.float64), np.asarray(box.spread, dtype=np.float64)
    least = floor * (high - low)
    kept = np.empty((0, len(low)))
    kept_scores = np.empty(0)
    best, history, evaluated = None, [], 0
    for k in range(rounds):
        z = box.clip(mean + std * rng.standard_normal((population, len(low))))
        if k == 0 and initial is not None:
            z = np.concatenate([box.clip(np.asarray(initial, dtype=np.float64).reshape(-1, len(low))), z])
        scores = np.asarray(objective(z, None if best is None else best[1]), dtype=np.float64)
        evaluated += len(z)
        top = int(np.argmin(scores))
        history.append(float(scores[top]))
        if best is None or scores[top] < best[1]:
            best = (z[top], float(scores[top]))
        pool, pool_scores = np.concatenate([kept, z]), np.concatenate([kept_scores, scores])
        order = np.argsort(pool_scores, kind="stable")[:elite]
        kept, kept_scores = pool[order], pool_scores[order]
        mean, std = kept.mean(axis=0), np.maximum(kept.std(axis=0), least)
    return {"point": [float(v) for v in best[0]], "score": best[1], "history": history, "evaluated": evaluated}
