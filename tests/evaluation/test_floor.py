"""The time-optimal floor: the distance covered at the limits in closed form, and the floor
never above the cycles of any controller, tuned-looking gains and the oracle included."""

import math

import numpy as np
import pytest

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation.floor import cycles_to_cover, floor_cycles
from vbc_trl.evaluation.oracle import oracle_search


def test_cycles_to_cover_matches_the_ramp_in_closed_form():
    # no acceleration limit worth the name: D / (V dt) cycles at full speed
    assert cycles_to_cover(1.0, 0.5, 1e9, 0.1) == math.ceil(1.0 / 0.05)
    # a pure ramp: k cycles cover step dt k (k + 1) / 2
    k = 7
    assert cycles_to_cover(0.01 * 0.1 * k * (k + 1) / 2, 1e9, 0.01, 0.1) == k
    assert cycles_to_cover(0.0, 1.0, 1.0, 0.1) == 0 and cycles_to_cover(1.0, math.inf, math.inf, 0.1) == 1


@pytest.mark.parametrize(("scenario", "names"), [
    ("paper", ["a-jm@2", "d-jm@adaptive:3.9:1.4:11"]),
    ("hard", ["d-jm@1.3", "d-jm@adaptive:2.7:1.2:60", "c-jm@3"]),
    ("visp_random", ["a-jm@3", "a-jm@adaptive:5.2:2.7:42", "c-jm@adaptive:4:0.4:30"]),
])
def test_the_floor_is_below_every_controller(scenario, names):
    episodes = 20
    floor = None
    for name in names:
        loop = make_loop(scenario, "analytic", 3, batch_size=episodes)
        records = rollout(loop, controller_from_name(name))
        if floor is None:
            floor = floor_cycles(loop.sim, np.stack([r.start_pose for r in records]))
        cycles = np.array([r.cycles for r in records if r.success])
        assert len(cycles) and np.all(cycles >= floor[[r.success for r in records]]), name
    oracle = oracle_search(scenario=scenario, seed=3, episodes=episodes, oracle_episodes=2, cache_dir=None,
                           space="mix_gain", beam=1, segments=4)
    for row in oracle["episodes"]:
        assert row["cycles"] >= floor[row["episode"]]
    assert floor.min() >= 1
