"""How much of the oracle's lead is knowledge of the noise: a noise-blind schedule is ranked
by its mean over the draws of the noise, each draw a lone robot of its seed."""

from __future__ import annotations

import numpy as np
import pytest

from vbc_trl.control.mix import applied_mix
from vbc_trl.evaluation.oracle import OracleProblem, baseline_laws, run_schedules, search_space


def test_a_noise_blind_schedule_is_ranked_by_its_mean_over_the_draws():
    """Over draws, a candidate's cycles are the mean of its runs (each run a lone robot of
    that seed, replayed here one by one) and it converged only if every run did; the
    noise-blind search then finds, per start, a schedule at least as fast on average over
    its draws as the baseline's law held constant (a candidate of its space)."""
    import json
    from pathlib import Path

    from vbc_trl.control.controllers import ValueSchedule, controller_from_name
    from vbc_trl.control.loop import make_loop
    from vbc_trl.control.rollout import rollout
    from vbc_trl.evaluation.oracle_noise import SEARCH_NOISE_SEED, noise_blind_schedules

    ladder = json.loads((Path(__file__).parents[2] / "docs/results/ladder/hard/results.json").read_text())
    oracle = {**ladder["oracle"], "per_episode": ladder["oracle"]["per_episode"][:2],
              "search": {**ladder["oracle"]["search"], "beam": 1, "segments": 4}}
    baseline = oracle["baseline"].removeprefix("tuned ")
    draws, n = 2, 2
    schedules = noise_blind_schedules(oracle, scenario="hard", baseline=baseline, draws=draws,
                                      overrides={"dynamics": "on"})
    space = search_space("mix_gain", laws=baseline_laws(baseline, "mix_gain"))

    def lone(controller, e, d):
        loop = make_loop("hard", "analytic", SEARCH_NOISE_SEED + d * n + e, dynamics="on")
        try:
            return rollout(loop, controller, starts=np.array([oracle["per_episode"][e]["start_pose"]]))[0]
        finally:
            loop.close()

    for e, schedule in enumerate(schedules):
        values = np.array(schedule, dtype=np.float64)[None]
        values[..., 0] = applied_mix(values[..., 0])
        found = [lone(ValueSchedule(values, 10), e, d) for d in range(draws)]
        base = [lone(controller_from_name(baseline), e, d) for d in range(draws)]
        assert all(r.success for r in found + base)
        assert np.mean([r.cycles for r in found]) <= np.mean([r.cycles for r in base])
        # the search's own ranking: the same mean, from the batched runs of every draw
        index = [int(np.flatnonzero((space.values == np.array(v)).all(axis=1))[0]) for v in schedule]
        problem = OracleProblem("hard", 0, e, np.array([r["start_pose"] for r in oracle["per_episode"]]),
                                {"dynamics": "on"}, 10, noise_seeds=tuple(SEARCH_NOISE_SEED + d * n + e for d in range(draws)))
        outcome = run_schedules(problem, space, np.array([index]), problem.start())
        assert outcome.cycles[0] == pytest.approx(np.mean([r.cycles for r in found]))
        assert outcome.success[0]
