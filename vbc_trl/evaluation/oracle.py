"""A clairvoyant bound for any policy that chooses the Jacobian mix (and the gain): per start,
the piecewise-constant schedule that converges fastest on that start *and that noise*,
found by search.

Two search spaces: ``mix``, the schedules of ``x(t)`` on the grid ``0, 0.1, ..., 1`` (the gain
the loop's); ``mix_gain``, of ``(x, lambda)(t)`` with ``x`` in 0, 0.5, 1 and ``lambda`` on a
log grid of ``GAINS`` values inside the env's gain range, plus given gain laws (the tuned
adaptive gain, with its mix), so that the bound is never worse than the baseline it is
compared with. A gain law here is ViSP's adaptive gain ``(L0, LINF, SLOPE)``; a constant
``lambda`` is ``(lambda, lambda, 1)``. Schedules hold a value for
``segment`` cycles (10) over ``segments`` segments (12; the last value is held to the end).
The search is a beam search over segments: it starts from the constant schedules (so the
bound is never worse than the best constant), then, segment by segment, tries every value for
the next segment of each of the ``beam`` best schedules, completed by holding that value, by
the schedule's own continuation or by the space's completions (x = 0, 0.5, 1; for
``mix_gain``, the three best constants). A schedule is ranked by (converged first)
convergence cycles, then velocity fluctuation. Analytic features only.

Exact noise. Robot ``i`` of an evaluation seeded ``seed`` draws its start and all its noise
from the seed ``seed + i`` alone (``vbc_trl.sim.streams``), so every candidate of a search
batch (``B = population``) is given that seed and sees exactly the noise of evaluation
episode ``i``. The search runs the numpy loop (``vbc_trl.control.rollout``); ``oracle_replay.oracle_records``
replays the found schedules in an ordinary TorchRL evaluation env and checks that every
episode reproduces the searched cycles, so neither a change in the simulator's draws nor a
difference between the two paths can silently break the pairing (the ``mix_gain`` schedules,
whose gain laws no env action holds, replay through the numpy evaluation instead).

Results are cached as JSON per scenario, seed and evaluation size (plus a hash of every
setting), so re-running the evaluation is cheap.

The search is this module's job; replaying its schedules as the bound's records and the
learned policies' share of its gain are ``vbc_trl.evaluation.oracle_replay``'s; how much of
its lead is knowledge of the noise, ``vbc_trl.evaluation.oracle_noise``'s.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control.controllers import ValueSchedule
from ..control.loop import make_loop
from ..control.mix import applied_mix
from ..control.record import EpisodeRecord
from ..control.rollout import rollout
from ..store.files import atomic_output
from ..store.options import MIX_GRID
from .metrics import velocity_fluctuation

GRID = MIX_GRID
#: The gains of the ``mix_gain`` space, and its mixes.
GAINS = 10
GAIN_MIXES = (0.0, 0.5, 1.0)
SEGMENT = 10
SEGMENTS = 12
BEAM = 4
COMPLETIONS = (0.0, 0.5, 1.0)
#: Cycles past the best schedule so far after which a candidate stops being simulated.
SLACK_CYCLES = 40
CACHE_VERSION = 3  # raised whenever the simulator's draws change, so stale entries are never read
DEFAULT_CACHE_DIR = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "vbc-trl"


@dataclass(frozen=True)
class OracleProblem:
    """Episode ``episode`` of an evaluation with ``seed``; ``starts``
    the evaluation's given starts (``None``: drawn from the scenario). With ``noise_seeds``
    a candidate runs from that start once per seed of it, each draw of the noise, and is
    ranked by its mean over them (``ScheduleOutcome.over_draws``): a schedule for the start
    that does not know the noise."""

    scenario: str
    seed: int
    episode: int
    starts: np.ndarray | None
    overrides: Mapping
    segment: int = SEGMENT
    noise_seeds: tuple[int, ...] | None = None

    def start(self) -> np.ndarray:
        if self.starts is not None:
            return np.asarray(self.starts[self.episode], dtype=np.float64)
        loop = make_loop(self.scenario, "analytic", self.robot_seed, **self.overrides)
        return loop.sim.draw_start(0)

    @property
    def robot_seed(self) -> int:
        """The seed of the evaluation's robot that runs this episode."""
        return int(self.seed) + int(self.episode)


@dataclass
class ScheduleOutcome:
    cycles: np.ndarray  # (P,) cycles to the end of the episode (or to the cap)
    success: np.ndarray
    lost: np.ndarray
    finished: np.ndarray  # ended (success, loss or truncation) before the cap
    fluctuation: np.ndarray
    final_error: np.ndarray

    @classmethod
    def of(cls, records: list[EpisodeRecord]) -> ScheduleOutcome:
        def column(value, dtype=np.float64):
            return np.array([value(r) for r in records], dtype=dtype)

        return cls(
            cycles=column(lambda r: r.cycles, np.int64),
            success=column(lambda r: r.success, bool),
            lost=column(lambda r: r.lost, bool),
            finished=column(lambda r: r.success or r.lost or r.truncated, bool),
            fluctuation=column(velocity_fluctuation),
            final_error=np.nan_to_num(column(lambda r: r.error_px[-1]), nan=np.inf),
        )

    @classmethod
    def over_draws(cls, records: list[EpisodeRecord], draws: int) -> ScheduleOutcome:
        """Candidate ``p``'s outcome over its ``draws`` runs ``records[p * draws : (p + 1) *
        draws]``: converged if every run converged, its cycles and fluctuation the runs' means,
        lost if any run lost a marker, its final error the worst."""
        one = cls.of(records)

        def per(values, reduce):
            return reduce(np.asarray(values).reshape(-1, draws), axis=1)

        return cls(cycles=per(one.cycles, np.mean), success=per(one.success, np.all), lost=per(one.lost, np.any),
                   finished=per(one.finished, np.all), fluctuation=per(one.fluctuation, np.mean),
                   final_error=per(one.final_error, np.max))

    def order(self) -> np.ndarray:
        """Candidates best first: converged by cycles then fluctuation, then unfinished by
        error, then failed (lost later is better)."""
        klass = np.where(self.success, 0, np.where(~self.finished, 1, 2))
        primary = np.where(self.success, self.cycles, np.where(~self.finished, self.final_error, -self.cycles))
        return np.lexsort((self.fluctuation, primary, klass))


@dataclass(frozen=True)
class SearchSpace:
    """The values a schedule's segment can take, ``(K, d)`` (``d = 1``: x; ``d = 4``: x and a
    gain law ``(L0, LINF, SLOPE)``), in the order of their indices; the values applied for
    them (the mix through the TorchRL policy's float32 action); and the completions of the
    beam search, by index (``None``: the three best constants)."""

    name: str
    values: np.ndarray
    applied: np.ndarray
    completions: tuple[int, ...] | None

    def as_json(self, index: int):
        row = self.values[index]
        return float(row[0]) if len(row) == 1 else [float(v) for v in row]


def search_space(name: str, gain_min: float = 0.05, gain_max: float = 8.0, laws=()) -> SearchSpace:
    """``mix``, or ``mix_gain`` with the gains inside ``(gain_min, gain_max)`` and the extra
    ``laws`` ``[(x, L0, LINF, SLOPE), ...]``."""
    if name == "mix":
        values = np.asarray(GRID, dtype=np.float64)[:, None]
        completions = tuple(int(np.flatnonzero(values[:, 0] == c)[0]) for c in COMPLETIONS)
        return SearchSpace(name, values, applied_mix(values), completions)
    span = gain_max / gain_min
    gains = np.geomspace(gain_min * span ** 0.02, gain_max / span ** 0.02, GAINS)
    rows = [(x, g, g, 1.0) for x in GAIN_MIXES for g in gains] + [tuple(map(float, law)) for law in laws]
    values = np.array(rows, dtype=np.float64)
    applied = values.copy()
    applied[:, 0] = applied_mix(values[:, 0])
    return SearchSpace(name, values, applied, None)


def run_schedules(problem: OracleProblem, space: SearchSpace, schedules: np.ndarray, start: np.ndarray,
                  cap: int | None = None) -> ScheduleOutcome:
    """Simulate ``schedules`` ``(P, S)`` (indices into ``space``) from ``start`` with episode
    ``problem.episode``'s noise for every candidate (or with each of ``problem.noise_seeds``),
    for at most ``cap`` cycles."""
    schedules = np.asarray(schedules, dtype=np.int64)
    seeds = (problem.robot_seed,) if problem.noise_seeds is None else tuple(problem.noise_seeds)
    schedules = np.repeat(schedules, len(seeds), axis=0)  # candidate-major: draws of a candidate together
    P = len(schedules)
    loop = make_loop(problem.scenario, "analytic", problem.seed, batch_size=P, **problem.overrides)
    try:
        loop.sim.seed_robots(np.tile(np.asarray(seeds, dtype=np.int64), P // len(seeds)))
        records = rollout(loop, ValueSchedule(space.applied[schedules], problem.segment),
                          starts=np.tile(start, (P, 1)), max_cycles=cap)
    finally:
        loop.close()
    return ScheduleOutcome.of(records) if problem.noise_seeds is None else ScheduleOutcome.over_draws(records, len(seeds))


def search_schedule(problem: OracleProblem, space: SearchSpace, *, beam: int = BEAM,
                    segments: int = SEGMENTS) -> dict:
    """The best schedule found for one start (see the module doc)."""
    start = problem.start()
    K = len(space.values)
    constants = np.repeat(np.arange(K)[:, None], segments, axis=1)
    outcome = run_schedules(problem, space, constants, start)
    order = outcome.order()
    best_constant = int(order[0])
    constant_cycles = [c.item() if s else None for c, s in zip(outcome.cycles, outcome.success, strict=True)]
    completions = space.completions or tuple(int(i) for i in order[:3])
    beam_rows = constants[order[:beam]]
    best = (constants[order[0]], _pick(outcome, order[0]))
    evaluated = K
    for k in range(1, segments):
        if problem.noise_seeds is None and best[1]["success"] and k * problem.segment >= best[1]["cycles"]:
            break  # later segments cannot change the best episode any more (over draws, the mean can hide a longer run)
        candidates = []
        for row in beam_rows:
            ends = {int(row[k + 1]) if k + 1 < segments else int(row[k]), *completions}
            for v in range(K):
                for c in sorted(ends | {v}):
                    candidates.append((*row[:k], v, *([c] * (segments - k - 1))))
        candidates = np.unique(np.asarray(candidates, dtype=np.int64), axis=0)
        cap = best[1]["cycles"] + SLACK_CYCLES if best[1]["success"] else None
        outcome = run_schedules(problem, space, candidates, start, cap=cap)
        evaluated += len(candidates)
        order = outcome.order()
        top = _pick(outcome, order[0])
        if _better(top, best[1]):
            best = (candidates[order[0]], top)
        beam_rows = candidates[order[:beam]]
    schedule, result = best
    labels = [f"{v:g}" if isinstance(v, float) else f"{v[0]:g}@{v[1]:.4g}"
              for v in (space.as_json(i) for i in range(K))]
    return {
        "episode": problem.episode,
        "start_pose": [float(v) for v in start],
        "schedule": [space.as_json(int(i)) for i in schedule],
        **result,
        f"best_constant_{'x' if space.name == 'mix' else 'value'}": space.as_json(best_constant),
        "best_constant_cycles": constant_cycles[best_constant],
        "constant_cycles": dict(zip(labels, constant_cycles, strict=True)),
        "evaluated_schedules": int(evaluated),
    }


def _pick(outcome: ScheduleOutcome, i: int) -> dict:
    cycles = outcome.cycles[i]
    return {"cycles": int(cycles) if np.issubdtype(outcome.cycles.dtype, np.integer) else float(cycles),
            "success": bool(outcome.success[i]),
            "lost": bool(outcome.lost[i]), "fluctuation": float(outcome.fluctuation[i])}


def _better(a: dict, b: dict) -> bool:
    if a["success"] != b["success"]:
        return a["success"]
    if not a["success"]:
        return False
    return (a["cycles"], a["fluctuation"]) < (b["cycles"], b["fluctuation"])


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value if isinstance(value, str | int | float | bool | type(None)) else repr(value)


def cache_path(cache_dir: str | os.PathLike, key: dict) -> Path:
    """``<cache_dir>/oracle-<scenario>-<seed>-<episodes>-<hash of every setting>.json``."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:10]
    name = Path(str(key["scenario"])).stem
    return Path(cache_dir) / f"oracle-{name}-{key['seed']}-{key['episodes']}-{digest}.json"


def oracle_search(
    *,
    scenario: str,
    seed: int,
    episodes: int,
    oracle_episodes: int,
    starts: np.ndarray | None = None,
    overrides: Mapping | None = None,
    beam: int = BEAM,
    segments: int = SEGMENTS,
    segment: int = SEGMENT,
    space: str = "mix",
    gain_range: tuple[float, float] = (0.05, 8.0),
    laws=(),
    cache_dir: str | os.PathLike | None = DEFAULT_CACHE_DIR,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Best schedules for the first ``oracle_episodes`` episodes of an evaluation of
    ``episodes`` episodes (``len(starts)`` if given) with ``seed``, in the search space
    ``space`` (``mix`` or ``mix_gain``, its gains inside ``gain_range``, with the gain laws
    ``laws``). Read from, or written to, the cache in ``cache_dir`` (``None``: no cache);
    ``result["cached"]`` tells which."""
    overrides = dict(overrides or {})
    if starts is not None:
        starts = np.asarray(starts, dtype=np.float64)
        episodes = len(starts)
    if not 1 <= int(oracle_episodes):
        raise ValueError(f"oracle_episodes={oracle_episodes!r} is not allowed: must be >= 1")
    if int(beam) < 1 or int(segments) < 1 or int(segment) < 1:
        raise ValueError("oracle beam, segments and segment must be >= 1")
    count = min(int(oracle_episodes), int(episodes))
    key = _jsonable({
        "version": CACHE_VERSION, "scenario": scenario, "seed": int(seed),
        "episodes": int(episodes), "oracle_episodes": count, "starts": starts,
        "overrides": overrides, "beam": int(beam), "segments": int(segments),
        "segment": int(segment), "grid": list(GRID),
        **({} if space == "mix" else {"space": space, "gain_range": list(gain_range), "gains": GAINS,
                                       "gain_mixes": list(GAIN_MIXES), "laws": [list(map(float, v)) for v in laws]}),
    })
    searched = search_space(space, *gain_range, laws=laws)
    path = cache_path(cache_dir, key) if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            cached = json.loads(path.read_text())
        except (OSError, ValueError):
            cached = None
        if cached is not None and cached.get("key") == key:
            if progress is not None:
                progress(count)
            return {**cached, "cached": True, "cache_path": str(path)}
    per_episode = []
    for i in range(count):
        problem = OracleProblem(scenario, int(seed), i, starts, overrides, int(segment))
        per_episode.append(search_schedule(problem, searched, beam=int(beam), segments=int(segments)))
        if progress is not None:
            progress(1)
    result = {"key": key, "segment": int(segment), "space": space, "gain_range": list(gain_range),
              "episodes": per_episode}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path) as tmp:
            tmp.write_text(json.dumps(result, indent=1))
    return {**result, "cached": False, "cache_path": str(path) if path is not None else None}


def baseline_laws(name: str, space: str) -> list:
    """The gain law of the classical controller ``name`` as extra values of the ``mix_gain``
    space (``[(x, L0, LINF, SLOPE)]`` for an adaptive gain; none otherwise), so that a search
    there can always do what the baseline does."""
    from ..control.controllers import controller_from_name
    from ..control.gains import AdaptiveGain

    if space != "mix_gain":
        return []
    base = controller_from_name(name)
    if not isinstance(base.gain, AdaptiveGain):
        return []
    return [(base.x, base.gain.gain_at_zero, base.gain.gain_at_infinity, base.gain.slope_at_zero)]
