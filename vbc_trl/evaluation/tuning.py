"""Tuning the classical baselines on training starts, so that a learned controller is compared
with the best a classical one can do, judged on other starts.

Training starts are the scenario's draws of robot seeds ``TRAIN_SEED + i``; every evaluation
uses seeds below it, so the two never share a start or a noise stream. Two families, each
searched with its Jacobian mix ``x`` as a continuous parameter in ``[0, 1]`` (``const:<x>``;
``d-jm``, ``a-jm``, ``c-jm`` at 0, 0.5 and 1), by the cross-entropy method
(``vbc_trl.evaluation.cem``, seeded):

* a constant gain: ``(x, log lambda)``, ``lambda`` in ``gain_range``; the first round also
  scores the grid of ``GAIN_GRID`` gains (log-spaced) at each of C-JM, D-JM and A-JM;
* ViSP's adaptive gain: ``(x, log L0, log(LINF / L0), log SLOPE)`` (so that ``LINF <= L0``),
  ``L0`` in ``gain_range``, ``SLOPE`` in ``SLOPE_RANGE``, started around the tuned constant
  gain ``(x_c, lambda_c)``: ``x_c``, ``L0 = e^0.5 lambda_c``, ``LINF = L0 / 2``, ``SLOPE = 30``
  (``ADAPTIVE_SPREAD`` around them); the first round also scores the tuned constant gain (an
  adaptive law with ``LINF = L0``) and ViSP's tutorial law ``(4, 0.4, 30)`` at each fixed
  mix, so the tuned adaptive gain scores no worse than the tuned constant one.

Continuous sequencing is not searched: it zeroes every episode's first command, and at the
tuned laws every ``mu`` tried cost cycles (``docs/results.md``, *The tuner*).

A candidate is rounded to the four significant digits of its controller name before it is
scored, so the name (``controller_from_name``) is exactly the controller scored. Its score is
its mean cycles on the training starts, a failed episode (target lost or step limit) counting
``FAILURE_CYCLES`` times the step limit; lower is better. All the candidates of a round run as
one batch of the numpy loop (robot ``c * E + i`` is episode ``i`` of candidate ``c``, seeded
``TRAIN_SEED + i``), so the comparison is paired and a candidate's score does not depend on
the others. After the first round a batch stops at ``CAP_FACTOR`` times the best score so far:
an episode still running then counts as failed, which only ever hurts candidates far worse
than the best.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..control.controllers import Classical
from ..control.gains import AdaptiveGain, ConstantGain
from ..control.loop import make_loop
from ..control.mix import NAMED_MIXES
from ..control.rollout import rollout
from ..store.files import atomic_output
from . import cem

#: The first robot seed of the training starts; evaluations use seeds below it.
TRAIN_SEED = 1_000_000
FAILURE_CYCLES = 2.0
GAIN_GRID = 32
CEM_ROUNDS = 12
CEM_POPULATION = 64
CEM_ELITE = 8
#: The constant search's start: the mix 0.5 with spread 0.5 (clipped into [0, 1]), the gain
#: the middle of the range (log) with spread ``CEM_SPREAD``.
CEM_SPREAD = 1.0
#: The adaptive search's spread around its start, in ``(x, log L0, log(LINF / L0), log SLOPE)``.
ADAPTIVE_SPREAD = (0.25, 0.5, 0.5, 1.0)
#: ViSP's tutorial adaptive gain ``(L0, LINF, SLOPE)``, scored at each fixed mix.
VISP_TUTORIAL = (4.0, 0.4, 30.0)
SLOPE_RANGE = (1.0, 1000.0)
CAP_FACTOR = 4.0
#: Version 2: each family's search over the mix (``families``); version 1 files (a search per
#: fixed mix, ``mixes``) are still read, for their ``best_constant`` and ``best_adaptive``.
VERSION = 2
READABLE_VERSIONS = (1, 2)


def _significant(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to the four significant digits of a controller name."""
    return np.vectorize(lambda v: float(f"{v:.4g}"), otypes=[np.float64])(values)


def laws(family: str, points: np.ndarray) -> np.ndarray:
    """The controllers of search points ``(P, d)``: ``(P, 2)`` rows ``(x, lambda)`` or
    ``(P, 4)`` rows ``(x, L0, LINF, SLOPE)``, rounded as their names are."""
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if family == "constant":
        rows = np.stack([points[:, 0], np.exp(points[:, 1])], axis=1)
    else:
        l0 = np.exp(points[:, 1])
        rows = np.stack([points[:, 0], l0, l0 * np.exp(points[:, 2]), np.exp(points[:, 3])], axis=1)
    return _significant(rows)


def law_name(row) -> str:
    """The controller name of one row of ``laws`` (``d-jm@1.3``, ``const:0.25@adaptive:2:1.2:22``)."""
    x = float(row[0])
    mix = next((name for name, value in NAMED_MIXES.items() if value == x), f"const:{x:.4g}")
    if len(row) == 2:
        return f"{mix}@{row[1]:.4g}"
    return f"{mix}@adaptive:{row[1]:.4g}:{row[2]:.4g}:{row[3]:.4g}"


def _scores(records, candidates: int, episodes: int, max_steps: int) -> np.ndarray:
    """Mean cycles per candidate, failures counted ``FAILURE_CYCLES * max_steps``."""
    cycles = np.array([r.cycles if r.success else FAILURE_CYCLES * max_steps for r in records])
    return cycles.reshape(candidates, episodes).mean(axis=1)


def score_laws(scenario: str, features: str, rows: np.ndarray, episodes: int, overrides: Mapping,
               cap: float | None = None) -> np.ndarray:
    """The score of each controller of ``rows`` (``laws``' rows: ``(x, lambda)`` or ``(x, L0,
    LINF, SLOPE)``) on the first ``episodes`` training starts, run for at most ``cap``
    cycles."""
    rows = np.atleast_2d(np.asarray(rows, dtype=np.float64))
    per_robot = np.repeat(rows, episodes, axis=0)
    gain = ConstantGain(per_robot[:, 1]) if rows.shape[1] == 2 else AdaptiveGain(*per_robot[:, 1:].T)
    loop = make_loop(scenario, features, TRAIN_SEED, batch_size=len(per_robot), **overrides)
    try:
        loop.sim.seed_robots(np.tile(TRAIN_SEED + np.arange(episodes), len(rows)))
        max_cycles = None if cap is None else int(math.ceil(cap))
        records = rollout(loop, Classical(per_robot[:, 0], gain), method="tuning", max_cycles=max_cycles)
        return _scores(records, len(rows), episodes, loop.config.max_steps)
    finally:
        loop.close()


def search_box(family: str, gain_min: float, gain_max: float, constant: tuple[float, float] | None = None) -> cem.Box:
    """The search space of ``family`` (see the module doc) and where CEM starts in it: for the
    adaptive family, around the tuned constant gain ``constant`` ``(x, lambda)``."""
    gains = (math.log(gain_min), math.log(gain_max))
    if family == "constant":
        return cem.Box(low=(0.0, gains[0]), high=(1.0, gains[1]), mean=(0.5, sum(gains) / 2),
                       spread=(0.5, CEM_SPREAD))
    x, gain = constant
    slopes = tuple(math.log(s) for s in SLOPE_RANGE)
    return cem.Box(low=(0.0, gains[0], math.log(gain_min / gain_max), slopes[0]),
                   high=(1.0, gains[1], 0.0, slopes[1]),
                   mean=(x, math.log(gain) + 0.5, math.log(0.5), math.log(VISP_TUTORIAL[2])),
                   spread=ADAPTIVE_SPREAD)


def tune_family(family: str, *, scenario: str, features: str, episodes: int, overrides: Mapping, seed: int,
                gain_min: float, gain_max: float, initial: np.ndarray,
                constant: tuple[float, float] | None = None) -> dict:
    """The best controller of ``family`` CEM finds (in ``search_box``), its first round also
    scoring the search points ``initial``."""
    def objective(points: np.ndarray, best: float | None) -> np.ndarray:
        cap = None if best is None else CAP_FACTOR * best
        return score_laws(scenario, features, laws(family, points), episodes, overrides, cap)

    found = cem.minimise(objective, search_box(family, gain_min, gain_max, constant), rounds=CEM_ROUNDS,
                         population=CEM_POPULATION, elite=CEM_ELITE, seed=seed, initial=initial)
    row = laws(family, np.asarray(found["point"]))[0]
    return {"name": law_name(row), "score": found["score"], "x": float(row[0]),
            "gain": float(row[1]) if family == "constant" else [float(v) for v in row[1:]],
            "history": found["history"], "evaluated": found["evaluated"]}


def fixed_mix_grid(scenario: str, features: str, episodes: int, overrides: Mapping,
                   gain_min: float, gain_max: float) -> dict:
    """The best of ``GAIN_GRID`` log-spaced constant gains at each of C-JM, D-JM and A-JM:
    ``{mix name: {"name", "score", "point"}}`` (``point`` in the constant family's search
    space)."""
    gains = np.geomspace(gain_min, gain_max, GAIN_GRID)
    points = np.array([(x, math.log(g)) for x in NAMED_MIXES.values() for g in gains])
    scores = score_laws(scenario, features, laws("constant", points), episodes, overrides).reshape(len(NAMED_MIXES), -1)
    out = {}
    for (mix, _), row_scores, row_points in zip(NAMED_MIXES.items(), scores, points.reshape(len(NAMED_MIXES), -1, 2),
                                                strict=True):
        best = int(np.argmin(row_scores))
        out[mix] = {"name": law_name(laws("constant", row_points[best])[0]), "score": float(row_scores[best]),
                    "point": [float(v) for v in row_points[best]]}
    return out


def tune_baselines(*, scenario: str, features: str = "analytic", episodes: int = 50, seed: int = 0,
                   overrides: Mapping | None = None, gain_min: float = 0.05,
                   gain_max: float = 8.0) -> dict:
    """The tuned constant and adaptive gains (each with its mix), by controller name
    (``controller_from_name`` reads them back), with the search's record."""
    overrides = dict(overrides or {})
    common = {"scenario": scenario, "features": features, "episodes": int(episodes), "overrides": overrides,
              "seed": int(seed), "gain_min": gain_min, "gain_max": gain_max}
    grid = fixed_mix_grid(scenario, features, int(episodes), overrides, gain_min, gain_max)
    constant = tune_family("constant", **common, initial=np.array([m["point"] for m in grid.values()]))
    l0, linf, slope = VISP_TUTORIAL
    seeds = [(constant["x"], math.log(constant["gain"]), 0.0, math.log(slope))]
    seeds += [(x, math.log(l0), math.log(linf / l0), math.log(slope)) for x in NAMED_MIXES.values()]
    adaptive = tune_family("adaptive", **common, initial=np.array(seeds), constant=(constant["x"], constant["gain"]))
    return {"version": VERSION, "scenario": scenario, "features": features, "episodes": int(episodes),
            "train_seed": TRAIN_SEED, "seed": int(seed), "overrides": overrides,
            "gain_range": [gain_min, gain_max], "slope_range": list(SLOPE_RANGE), "failure_cycles": FAILURE_CYCLES,
            "search": {"method": "cem", "rounds": CEM_ROUNDS, "population": CEM_POPULATION, "elite": CEM_ELITE,
                       "gain_grid": GAIN_GRID, "cap_factor": CAP_FACTOR},
            "fixed_mix_grid": {mix: {k: v for k, v in m.items() if k != "point"} for mix, m in grid.items()},
            "families": {"constant": constant, "adaptive": adaptive},
            **{f"best_{f}": {"name": r["name"], "score": r["score"]}
               for f, r in (("constant", constant), ("adaptive", adaptive))}}


def write_tuning(result: dict, path: str | Path) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(result, indent=1))


def read_tuning(path: str | Path) -> dict:
    """A tuning file (of a version in ``READABLE_VERSIONS``); ``ValueError`` naming the file
    and what is wrong."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"cannot read the tuned baselines file {str(path)!r}: {err}") from None
    if not isinstance(data, dict) or data.get("version") not in READABLE_VERSIONS or "best_adaptive" not in data:
        raise ValueError(f"{str(path)!r} is not a tuned baselines file of version "
                         f"{' or '.join(map(str, READABLE_VERSIONS))} (write one with --tune-baselines on a new path)")
    return data
