"""The oracle bound: its candidates see exactly the evaluation episode's noise, its schedule
is at least as good as the best constant x on the same start and noise, and its cache is
hit on the second run."""

from __future__ import annotations

import numpy as np
import pytest

from vbc_trl.evaluation import oracle as oracle_module
from vbc_trl.evaluation.oracle import (
    GRID,
    OracleProblem,
    oracle_records,
    oracle_search,
    run_schedules,
    search_space,
)
from vbc_trl.evaluation.rollouts import evaluate

SEED, EPISODES = 2, 3
#: A small search: 4 segments of 30 cycles, beam 2.
SMALL = {"beam": 2, "segments": 4, "segment": 30}


@pytest.fixture(scope="module")
def constants():
    """Cycles of every constant x under the ordinary evaluation (the env and its policies)."""
    out = evaluate({f"{x:g}": f"const:{x:g}" for x in GRID}, scenario="random",
                   features="analytic", episodes=EPISODES, seed=SEED)
    return {x: out[f"{x:g}"] for x in GRID}


def test_candidates_see_the_noise_of_the_evaluation_episode(constants):
    """Every candidate of a batch sees exactly the noise of evaluation episode i."""
    schedules = np.repeat(np.arange(len(GRID))[:, None], 2, axis=1)  # every constant x
    for i in (0, 2):
        problem = OracleProblem("random", SEED, i, None, {}, segment=30)
        start = problem.start()
        np.testing.assert_allclose(start, constants[0.0][i].start_pose, atol=1e-6)  # float32 record
        outcome = run_schedules(problem, search_space("mix"), schedules, start)
        assert list(outcome.cycles) == [constants[x][i].cycles for x in GRID]


def test_oracle_beats_or_ties_the_best_constant_and_is_cached(tmp_path, constants, monkeypatch):
    result = oracle_search(scenario="random", seed=SEED, episodes=EPISODES, oracle_episodes=1,
                           cache_dir=tmp_path, **SMALL)
    assert not result["cached"]
    row = result["episodes"][0]
    best_constant = min(constants[x][0].cycles for x in GRID if constants[x][0].success)
    assert row["success"] and row["cycles"] <= best_constant
    assert row["best_constant_cycles"] == best_constant
    # the replay in an ordinary env reproduces the searched episode (raises otherwise)
    records = oracle_records(result, scenario="random", seed=SEED, episodes=EPISODES)
    assert records[0].cycles == row["cycles"]
    # the replay runs the TorchRL env: float32 records
    np.testing.assert_allclose(records[0].s[0], constants[0.5][0].s[0], rtol=1e-6)

    def no_search(*args, **kwargs):
        raise AssertionError("the cache was not used")

    monkeypatch.setattr(oracle_module, "search_schedule", no_search)
    again = oracle_search(scenario="random", seed=SEED, episodes=EPISODES, oracle_episodes=1,
                          cache_dir=tmp_path, **SMALL)
    assert again["cached"] and again["episodes"] == result["episodes"]
    assert len(list(tmp_path.glob("oracle-random-2-3-*.json"))) == 1
    # another setting is another cache entry, not a stale hit
    with pytest.raises(AssertionError, match="cache"):
        oracle_search(scenario="random", seed=SEED + 1, episodes=EPISODES, oracle_episodes=1,
                      cache_dir=tmp_path, **SMALL)


def test_gain_schedules_search_and_replay_exactly(tmp_path):
    """The (x, lambda) search with a given adaptive law: at least as good as its best constant
    and as that law alone, and its schedule replays to the same cycles in an evaluation."""
    from vbc_trl.control.controllers import controller_from_name
    from vbc_trl.control.loop import make_loop
    from vbc_trl.control.rollout import rollout

    law = (0.0, 2.7, 1.2, 60.0)
    result = oracle_search(scenario="hard", seed=SEED, episodes=2, oracle_episodes=1, cache_dir=None,
                           space="mix_gain", beam=1, segments=3, segment=10, laws=[law])
    row = result["episodes"][0]
    assert row["success"] and row["cycles"] <= row["best_constant_cycles"]
    assert all(len(v) == 4 for v in row["schedule"])
    alone = rollout(make_loop("hard", "analytic", SEED, batch_size=1),
                    controller_from_name("d-jm@adaptive:2.7:1.2:60"))[0]
    assert row["cycles"] <= alone.cycles
    records = oracle_records(result, scenario="hard", seed=SEED, episodes=2)
    assert records[0].cycles == row["cycles"]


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
    from vbc_trl.evaluation.oracle import SEARCH_NOISE_SEED, noise_blind_schedules

    ladder = json.loads((Path(__file__).parents[2] / "docs/results/ladder/hard/results.json").read_text())
    oracle = {**ladder["oracle"], "per_episode": ladder["oracle"]["per_episode"][:2],
              "search": {**ladder["oracle"]["search"], "beam": 1, "segments": 4}}
    baseline = oracle["baseline"].removeprefix("tuned ")
    draws, n = 2, 2
    schedules = noise_blind_schedules(oracle, scenario="hard", baseline=baseline, draws=draws,
                                      overrides={"dynamics": "on"})
    space = search_space("mix_gain", laws=oracle_module.baseline_laws(baseline, "mix_gain"))

    def lone(controller, e, d):
        loop = make_loop("hard", "analytic", SEARCH_NOISE_SEED + d * n + e, dynamics="on")
        try:
            return rollout(loop, controller, starts=np.array([oracle["per_episode"][e]["start_pose"]]))[0]
        finally:
            loop.close()

    for e, schedule in enumerate(schedules):
        values = np.array(schedule, dtype=np.float64)[None]
        values[..., 0] = oracle_module.applied_mix(values[..., 0])
        found = [lone(ValueSchedule(values, 10), e, d) for d in range(draws)]
        base = [lone(controller_from_name(baseline), e, d) for d in range(draws)]
        assert all(r.success for r in found + base)
        assert np.mean([r.cycles for r in found]) <= np.mean([r.cycles for r in base])
        # the search's own ranking: the same mean, from the batched runs of every draw
        index = [int(np.flatnonzero((space.values == np.array(v)).all(axis=1))[0]) for v in schedule]
        problem = OracleProblem("hard", 0, e, np.array([r["start_pose"] for r in oracle["per_episode"]]),
                                {"dynamics": "on"}, 10, noise_seeds=tuple(SEARCH_NOISE_SEED + d * n + e for d in range(draws)))
        outcome = run_schedules(problem, space, np.array([index]), problem.start())
        assert outcome.cycles[0] == pytest.approx(np.mean([r.cycles for r in found])) and outcome.success[0]
