"""The oracle's search: its candidates see exactly the evaluation episode's noise, its schedule
is at least as good as the best constant x (and as a given gain law) on the same start and
noise, and its cache is hit on the second run."""

from __future__ import annotations

import numpy as np
import pytest

from vbc_trl.evaluation import oracle as oracle_module
from vbc_trl.evaluation.oracle import (
    GRID,
    OracleProblem,
    oracle_search,
    run_schedules,
    search_space,
)
from vbc_trl.evaluation.rollouts import evaluate

SEED, EPISODES = 2, 3
#: A small search: 4 segments of 30 cycles, beam 2.
SMALL = {"beam": 2, "segments": 4, "segment": 30}
#: An adaptive gain law of the ``mix_gain`` space: ``(x, L0, LINF, SLOPE)``.
LAW = (0.0, 2.7, 1.2, 60.0)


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
    assert row["success"]
    assert row["cycles"] <= best_constant
    assert row["best_constant_cycles"] == best_constant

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


def test_gain_schedules_search_beats_its_constants_and_its_law():
    """The (x, lambda) search with a given adaptive law: at least as good as its best constant
    and as that law alone."""
    from vbc_trl.control.controllers import controller_from_name
    from vbc_trl.control.loop import make_loop
    from vbc_trl.control.rollout import rollout

    result = oracle_search(scenario="hard", seed=SEED, episodes=2, oracle_episodes=1, cache_dir=None,
                           space="mix_gain", beam=1, segments=3, segment=10, laws=[LAW])
    row = result["episodes"][0]
    assert row["success"]
    assert row["cycles"] <= row["best_constant_cycles"]
    assert all(len(v) == 4 for v in row["schedule"])
    alone = rollout(make_loop("hard", "analytic", SEED, batch_size=1),
                    controller_from_name("d-jm@adaptive:2.7:1.2:60"))[0]
    assert row["cycles"] <= alone.cycles
