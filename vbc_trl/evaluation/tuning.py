"""Tuning the classical baselines on training starts, so that a learned controller is compared
with the best a classical one can do, judged on other starts.

Training starts are the scenario's draws of robot seeds ``TRAIN_SEED + i``; every evaluation
uses seeds below it, so the two never share a start or a noise stream. For each Jacobian mix
(C-JM, D-JM, A-JM):

* the best constant gain on a log grid of ``GAIN_GRID`` values in ``[gain_min, gain_max]``;
* the best adaptive gain ``(L0, LINF, SLOPE)`` by the cross-entropy method (CEM) in log space,
  started around ViSP's tutorial values ``(4, 0.4, 30)``.

A candidate's score is its mean cycles on the training starts, a failed episode (target lost
or step limit) counting ``FAILURE_CYCLES`` times the step limit; lower is better. All the
candidates of a round run as one batch of the numpy loop (robot ``c * E + i`` is episode ``i``
of candidate ``c``, seeded ``TRAIN_SEED + i``), so the comparison is paired. A CEM round stops
at ``CAP_FACTOR`` times the best score so far: an episode still running then counts as failed,
which only ever hurts candidates far worse than the best.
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
from ..files import atomic_output

#: The first robot seed of the training starts; evaluations use seeds below it.
TRAIN_SEED = 1_000_000
FAILURE_CYCLES = 2.0
GAIN_GRID = 32
CEM_ROUNDS = 8
CEM_POPULATION = 48
CEM_ELITE = 8
#: Where CEM starts: ViSP's tutorial gain, and a wide spread (log units) around it.
CEM_START = (4.0, 0.4, 30.0)
CEM_SPREAD = 1.0
CAP_FACTOR = 4.0
VERSION = 1


def _scores(records, candidates: int, episodes: int, max_steps: int) -> np.ndarray:
    """Mean cycles per candidate, failures counted ``FAILURE_CYCLES * max_steps``."""
    cycles = np.array([r.cycles if r.success else FAILURE_CYCLES * max_steps for r in records])
    return cycles.reshape(candidates, episodes).mean(axis=1)


def score_candidates(scenario: str, features: str, mix: float, gain, candidates: int,
                     episodes: int, overrides: Mapping, cap: float | None = None) -> np.ndarray:
    """The score of each of ``candidates`` gain laws (``gain``'s parameters hold one value per
    robot: each repeated ``episodes`` times) with the mix ``mix``, on the training starts,
    run for at most ``cap`` cycles."""
    loop = make_loop(scenario, features, TRAIN_SEED, batch_size=candidates * episodes, **overrides)
    try:
        loop.sim.seed_robots(np.tile(TRAIN_SEED + np.arange(episodes), candidates))
        max_cycles = None if cap is None else int(math.ceil(cap))
        records = rollout(loop, Classical(mix, gain), method="tuning", max_cycles=max_cycles)
        return _scores(records, candidates, episodes, loop.config.max_steps)
    finally:
        loop.close()


def tune_constant(scenario: str, features: str, mix: float, episodes: int, overrides: Mapping,
                  gain_min: float, gain_max: float) -> dict:
    gains = np.geomspace(gain_min, gain_max, GAIN_GRID)
    scores = score_candidates(scenario, features, mix, ConstantGain(np.repeat(gains, episodes)),
                              len(gains), episodes, overrides)
    best = int(np.argmin(scores))
    return {"gain": float(gains[best]), "score": float(scores[best]),
            "grid": [[float(g), float(s)] for g, s in zip(gains, scores, strict=True)]}


def tune_adaptive(scenario: str, features: str, mix: float, episodes: int, overrides: Mapping,
                  seed: int, gain_max: float) -> dict:
    """CEM over ``log(L0), log(LINF / L0), log(SLOPE)`` (so that ``LINF <= L0``), L0 at most
    ``gain_max``."""
    rng = np.random.default_rng(seed)
    mean = np.log([CEM_START[0], CEM_START[1] / CEM_START[0], CEM_START[2]])
    std = np.full(3, CEM_SPREAD)
    best, history = None, []
    for _ in range(CEM_ROUNDS):
        z = mean + std * rng.standard_normal((CEM_POPULATION, 3))
        z[:, 0] = np.minimum(z[:, 0], math.log(gain_max))
        z[:, 1] = np.minimum(z[:, 1], 0.0)
        l0, linf, slope = np.exp(z[:, 0]), np.exp(z[:, 0] + z[:, 1]), np.exp(z[:, 2])
        gain = AdaptiveGain(*(np.repeat(v, episodes) for v in (l0, linf, slope)))
        cap = None if best is None else CAP_FACTOR * best["score"]
        scores = score_candidates(scenario, features, mix, gain, CEM_POPULATION, episodes, overrides, cap)
        elite = np.argsort(scores)[:CEM_ELITE]
        mean, std = z[elite].mean(0), np.maximum(z[elite].std(0), 0.05)
        top = int(elite[0])
        history.append(float(scores[top]))
        if best is None or scores[top] < best["score"]:
            best = {"gain": [float(l0[top]), float(linf[top]), float(slope[top])], "score": float(scores[top])}
    return {**best, "history": history}


def _name(mix: str, gain) -> str:
    if isinstance(gain, list):
        return f"{mix}@adaptive:{gain[0]:.4g}:{gain[1]:.4g}:{gain[2]:.4g}"
    return f"{mix}@{gain:.4g}"


def tune_baselines(*, scenario: str, features: str = "analytic", episodes: int = 50, seed: int = 0,
                   overrides: Mapping | None = None, gain_min: float = 0.05,
                   gain_max: float = 8.0) -> dict:
    """The tuned constant and adaptive gains of every mix, and the best of each family over
    the mixes, by controller name (``controller_from_name`` reads them back)."""
    overrides = dict(overrides or {})
    out = {"version": VERSION, "scenario": scenario, "features": features, "episodes": int(episodes),
           "train_seed": TRAIN_SEED, "seed": int(seed), "overrides": overrides,
           "gain_range": [gain_min, gain_max], "failure_cycles": FAILURE_CYCLES, "mixes": {}}
    for name, x in NAMED_MIXES.items():
        constant = tune_constant(scenario, features, x, episodes, overrides, gain_min, gain_max)
        adaptive = tune_adaptive(scenario, features, x, episodes, overrides, seed, gain_max)
        constant["name"], adaptive["name"] = _name(name, constant["gain"]), _name(name, adaptive["gain"])
        out["mixes"][name] = {"constant": constant, "adaptive": adaptive}
    for family in ("constant", "adaptive"):
        best = min(out["mixes"].values(), key=lambda m: m[family]["score"])[family]
        out[f"best_{family}"] = {"name": best["name"], "score": best["score"]}
    return out


def write_tuning(result: dict, path: str | Path) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(result, indent=1))


def read_tuning(path: str | Path) -> dict:
    """A tuning file; ``ValueError`` naming the file and what is wrong."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ValueError(f"cannot read the tuned baselines file {str(path)!r}: {err}") from None
    if not isinstance(data, dict) or data.get("version") != VERSION or "best_adaptive" not in data:
        raise ValueError(f"{str(path)!r} is not a tuned baselines file of version {VERSION} "
                         "(write one with --tune-baselines on a new path)")
    return data
