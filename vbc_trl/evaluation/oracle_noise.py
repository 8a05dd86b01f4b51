"""How much of the oracle's lead is its knowledge of the noise (``recipes/oracle_noise.py``):
the found schedules (``vbc_trl.evaluation.oracle``) replayed with other draws of every noise
stream, beside a baseline, and the schedules searched blind to the noise (best on average over
draws of it), which know the start but not the noise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping

import numpy as np

from ..control.controllers import ValueSchedule
from ..control.loop import make_loop
from ..control.mix import applied_mix
from ..control.rollout import rollout
from .oracle import OracleProblem, baseline_laws, search_schedule, search_space

#: The first robot seed of ``replay_with_other_noise``'s noise draws, and of
#: ``noise_blind_schedules``' search draws: above the held-out (0, 1, ...) and the training
#: starts' (1,000,000, ...) seeds, and apart from each other.
OTHER_NOISE_SEED = 2_000_000
SEARCH_NOISE_SEED = 3_000_000


def _applied(schedules) -> np.ndarray:
    """Schedules as ``ValueSchedule`` takes them: ``(n, S, d)``, the mix as applied."""
    values = np.array(schedules, dtype=np.float64)
    values = values[..., None] if values.ndim == 2 else values  # the mix space: (n, S) mixes
    values[..., 0] = applied_mix(values[..., 0])
    return values


def noise_blind_schedules(oracle: Mapping, *, scenario: str, baseline: str, draws: int,
                          overrides: Mapping | None = None, gain_range: tuple[float, float] = (0.05, 8.0),
                          progress: Callable[[int], None] | None = None) -> list:
    """Per start of ``oracle`` (a report's ``oracle`` entry), the schedule of the oracle's
    search space (with ``baseline``'s gain law, as the oracle's) that converges fastest on
    average over ``draws`` draws of the noise (robot seeds from ``SEARCH_NOISE_SEED``): what a
    schedule can gain from knowing the start but not the noise."""
    search = oracle["search"]
    space = search_space(search["space"], *gain_range, laws=baseline_laws(baseline, search["space"]))
    found = list(oracle["per_episode"])
    n = len(found)
    starts = np.asarray([row["start_pose"] for row in found], dtype=np.float64)
    schedules = []
    for e in range(n):
        seeds = tuple(int(SEARCH_NOISE_SEED + d * n + e) for d in range(int(draws)))
        problem = OracleProblem(scenario, 0, e, starts, dict(overrides or {}), int(search["segment"]),
                                noise_seeds=seeds)
        schedules.append(search_schedule(problem, space, beam=int(search["beam"]),
                                         segments=int(search["segments"]))["schedule"])
        if progress is not None:
            progress(1)
    return schedules


def replay_with_other_noise(oracle: Mapping, *, scenario: str, baseline: str, draws: int,
                            overrides: Mapping | None = None, schedules: Mapping | None = None) -> dict:
    """How much of the oracle's lead is its knowledge of the noise: the found schedules of
    ``oracle`` (a report's ``oracle`` entry: ``per_episode`` and ``search``) replayed from
    their own starts, with their own noise (which must reproduce the searched cycles) and
    with ``draws`` other draws of all the noise each (robot seeds from ``OTHER_NOISE_SEED``),
    beside the classical controller ``baseline`` (a name) and the further ``schedules``
    (name -> one schedule per start, e.g. ``noise_blind_schedules``) on the same episodes.
    Returns the cycles to success (NaN: not converged) ``<name>_own`` ``(n,)`` and
    ``<name>_other`` ``(draws, n)`` of each, and the seeds of the other draws."""
    from ..control.controllers import controller_from_name

    found = list(oracle["per_episode"])
    n = len(found)
    starts = np.array([row["start_pose"] for row in found], dtype=np.float64)
    segment = int(oracle["search"]["segment"])
    sets = {"oracle": [row["schedule"] for row in found], **dict(schedules or {})}
    controllers = {name: functools.partial(ValueSchedule, _applied(values), segment) for name, values in sets.items()}
    controllers["baseline"] = functools.partial(controller_from_name, baseline)
    seeds = [np.array([int(row["episode"]) for row in found])]
    seeds += [OTHER_NOISE_SEED + k * n + np.arange(n) for k in range(int(draws))]
    cycles = {name: np.full((len(seeds), n), np.nan) for name in controllers}
    for d, robot_seeds in enumerate(seeds):
        for name, make in controllers.items():
            loop = make_loop(scenario, "analytic", None, batch_size=n, **dict(overrides or {}))
            try:
                loop.sim.seed_robots(robot_seeds)
                records = rollout(loop, make(), starts=starts)
            finally:
                loop.close()
            cycles[name][d] = [r.cycles if r.success else np.nan for r in records]
    if not np.array_equal(cycles["oracle"][0], [row["cycles"] if row["success"] else np.nan for row in found],
                          equal_nan=True):
        raise RuntimeError("oracle: the found schedules do not reproduce their searched cycles with their own "
                           "noise: the report is from another version of the simulator")
    return {"episodes": [int(row["episode"]) for row in found], "baseline": baseline,
            "seeds": [s.tolist() for s in seeds[1:]],
            **{f"{name}_own": c[0] for name, c in cycles.items()},
            **{f"{name}_other": c[1:] for name, c in cycles.items()}}
