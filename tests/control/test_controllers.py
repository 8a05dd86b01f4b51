"""The classical controllers: names parsed into a mix, a gain law and sequencing (with
one-line errors), a fixed mix for every robot and cycle (or one per robot, each robot's episode
its own), and per-robot schedules switching at
segment boundaries, with the mixes the TorchRL policies apply."""

import numpy as np
import pytest

from vbc_trl.control.controllers import Classical, MixSchedule, controller_from_name
from vbc_trl.control.gains import AdaptiveGain, ConstantGain
from vbc_trl.control.loop import make_loop
from vbc_trl.control.mix import applied_mix
from vbc_trl.control.rollout import rollout


def test_names_give_the_mix_the_gain_and_sequencing():
    c = controller_from_name("c-jm")
    assert (c.x, c.gain, c.mu) == (1.0, None, None)
    c = controller_from_name("const:0.3@0.7")
    assert (c.x, c.gain, c.mu) == (0.3, 0.7, None)
    c = controller_from_name("a-jm@adaptive:4:0.4:30+seq:4")
    assert c.x == 0.5 and c.gain == AdaptiveGain(4.0, 0.4, 30.0) and c.mu == 4.0


@pytest.mark.parametrize(("name", "message"), [
    ("x-jm", "unknown policy name 'x-jm'"),
    ("c-jm@", "empty @GAIN"),
    ("c-jm@fast", "cannot parse the gain 'fast'"),
    ("c-jm@-0.5", "must be >= 0"),
    ("c-jm@adaptive:4:0.4", "needs three numbers"),
    ("c-jm@adaptive:0.4:4:30", "L0=0.4 < LINF=4"),
    ("c-jm@0.5+seq:x", "cannot parse the sequencing mu 'x'"),
    ("c-jm@0.5+seq:0", "must be > 0"),
    ("c-jm@0.5+turbo", "cannot parse '\\+turbo'"),
    ("c-jm+seq:4", "needs a gain"),
])
def test_bad_names_are_one_line_errors(name, message):
    with pytest.raises(ValueError, match=message) as info:
        controller_from_name(name)
    assert "\n" not in str(info.value)


def test_classical_commands_every_robot_alike():
    loop = make_loop("random", "analytic", batch_size=3)
    cycle = loop.reset()
    command = controller_from_name("c-jm@0.7")(cycle)
    np.testing.assert_array_equal(command.mix, np.full(3, applied_mix(1.0)))
    assert command.mix[0] == pytest.approx(1.0, abs=1e-12) and command.gain == 0.7
    assert Classical(0.3)(cycle).gain is None and Classical(0.3)(cycle).mix[0] == applied_mix(0.3)


def test_a_mix_per_robot_runs_each_robot_as_its_own_controller():
    """A batch of three mixes gives each robot the episode a one-mix controller gives it."""
    mixes = np.array([0.0, 0.281, 1.0])
    loop = make_loop("hard", "analytic", 0, batch_size=3)
    loop.sim.seed_robots(np.array([7, 7, 7]))
    batch = rollout(loop, Classical(mixes, ConstantGain(1.2)))
    for x, record in zip(mixes, batch, strict=True):
        alone = make_loop("hard", "analytic", 0, batch_size=1)
        alone.sim.seed_robots(np.array([7]))
        (one,) = rollout(alone, Classical(x, ConstantGain(1.2)))
        assert one.cycles == record.cycles
        np.testing.assert_array_equal(one.mix, record.mix)
    assert len({r.cycles for r in batch}) > 1  # the mixes do differ


def test_schedules_switch_at_segments_and_hold_the_last_value():
    loop = make_loop("random", "analytic", batch_size=2)
    schedule = MixSchedule(np.array([[0.0, 1.0, 0.5], [1.0, 0.0, 0.2]]), segment=2)
    cycle = loop.reset()
    seen = []
    for _ in range(8):
        mix = schedule(cycle).mix
        seen.append(mix.copy())
        cycle = loop.step(mix)
    seen = np.array(seen)
    np.testing.assert_allclose(seen[:, 0], [0, 0, 1, 1, 0.5, 0.5, 0.5, 0.5], atol=1e-7)
    np.testing.assert_allclose(seen[:, 1], [1, 1, 0, 0, 0.2, 0.2, 0.2, 0.2], atol=1e-7)
