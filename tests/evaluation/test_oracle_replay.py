"""The oracle's bound as records: the found schedules replay to their searched cycles in an
evaluation (the TorchRL env for the mix, the numpy loop for the gain schedules), and the share
of its gain is the ratio of the mean gains on the episodes where all three converged."""

from __future__ import annotations

import numpy as np
import pytest

from vbc_trl.evaluation.oracle import oracle_search
from vbc_trl.evaluation.oracle_replay import oracle_records, share_of_gain
from vbc_trl.evaluation.rollouts import evaluate

SEED, EPISODES = 2, 3


def test_a_found_mix_schedule_replays_to_its_cycles_in_the_env():
    result = oracle_search(scenario="random", seed=SEED, episodes=EPISODES, oracle_episodes=1,
                           cache_dir=None, beam=2, segments=4, segment=30)
    records = oracle_records(result, scenario="random", seed=SEED, episodes=EPISODES)
    assert records[0].cycles == result["episodes"][0]["cycles"]
    # the replay runs the TorchRL env: float32 records, the start of evaluation episode 0
    constant = evaluate({"x": "const:0.5"}, scenario="random", features="analytic", episodes=EPISODES,
                        seed=SEED)["x"]
    np.testing.assert_allclose(records[0].s[0], constant[0].s[0], rtol=1e-6)


def test_a_found_gain_schedule_replays_to_its_cycles():
    law = (0.0, 2.7, 1.2, 60.0)
    result = oracle_search(scenario="hard", seed=SEED, episodes=2, oracle_episodes=1, cache_dir=None,
                           space="mix_gain", beam=1, segments=3, segment=10, laws=[law])
    records = oracle_records(result, scenario="hard", seed=SEED, episodes=2)
    assert records[0].cycles == result["episodes"][0]["cycles"]


def test_a_replay_that_does_not_reproduce_the_search_is_refused():
    result = oracle_search(scenario="random", seed=SEED, episodes=EPISODES, oracle_episodes=1,
                           cache_dir=None, beam=1, segments=2, segment=30)
    forged = {**result, "episodes": [{**result["episodes"][0], "cycles": result["episodes"][0]["cycles"] + 1}]}
    with pytest.raises(RuntimeError, match="pairing is broken"):
        oracle_records(forged, scenario="random", seed=SEED, episodes=EPISODES)


def test_the_share_of_gain_is_the_ratio_of_the_mean_gains_over_the_converged_episodes():
    runs = evaluate({"base": "c-jm", "learned": "a-jm", "bound": "d-jm"}, scenario="hard", features="analytic",
                    episodes=4, seed=SEED, dynamics="on")
    share = share_of_gain(runs["learned"], runs["base"], runs["bound"], seed=0)
    rows = [(b.cycles, x.cycles, o.cycles) for b, x, o in zip(runs["base"], runs["learned"], runs["bound"], strict=True)
            if b.success and x.success and o.success]
    assert share["pairs"] == len(rows)
    bound_gain = sum(b - o for b, _, o in rows) / len(rows)
    learned_gain = sum(b - x for b, x, _ in rows) / len(rows)
    assert share["bound_gain"] == pytest.approx(bound_gain)
    assert share["learned_gain"] == pytest.approx(learned_gain)
    assert share["share"] == pytest.approx(learned_gain / bound_gain if bound_gain > 0 else float("nan"), nan_ok=True)
