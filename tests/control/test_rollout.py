"""Numpy rollouts against a second code path, the TorchRL env with the fixed policies: the same
controller gives the same episodes, cycle for cycle, with every disturbance on."""

import numpy as np
import pytest

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation.rollouts import evaluate

EPISODES, SEED = 4, 5


@pytest.mark.parametrize("name", ["c-jm", "a-jm", "const:0.3"])
def test_numpy_and_torchrl_rollouts_give_the_same_episodes(name):
    loop = make_loop("random", "analytic", SEED, batch_size=EPISODES)
    numpy_records = rollout(loop, controller_from_name(name), method=name)
    torch_records = evaluate({name: name}, scenario="random", features="analytic",
                             episodes=EPISODES, seed=SEED)[name]
    for a, b in zip(numpy_records, torch_records, strict=True):
        assert (a.cycles, a.success, a.lost) == (b.cycles, b.success, b.lost)
        for field in ("s", "pose", "twist", "mix", "gain", "reward", "error_px"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-5, atol=1e-5,
                                       err_msg=field)  # the TorchRL records pass through float32


def test_the_record_holds_the_gain_of_each_cycle():
    loop = make_loop("random", "analytic", SEED, batch_size=2)
    constant = rollout(loop, controller_from_name("a-jm@0.7"))
    assert all(np.array_equal(r.gain, np.full(r.cycles, 0.7)) for r in constant)
    adaptive = rollout(loop, controller_from_name("a-jm@adaptive:4:0.4:30"))
    for record in adaptive:  # ViSP's law: towards 0.4 far from the goal, 4 at it
        assert 0.4 <= record.gain[0] < record.gain[-1] < 4.0


def test_max_cycles_cuts_every_episode():
    loop = make_loop("random", "analytic", SEED, batch_size=2)
    records = rollout(loop, controller_from_name("a-jm"), max_cycles=7)
    assert [r.cycles for r in records] == [7, 7]
    assert not any(r.success or r.lost or r.truncated for r in records)


def test_given_starts_are_used():
    loop = make_loop("random", "analytic", SEED, batch_size=2)
    starts = np.array([[0.1, 0.2, 0.3], [0.2, 0.1, -0.3]])
    records = rollout(loop, controller_from_name("d-jm"), starts=starts)
    np.testing.assert_array_equal([r.start_pose for r in records], starts)
    assert all(r.success for r in records)
