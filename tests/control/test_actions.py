"""What an action commands: the columns, the closed-form gain of a share, the fixed mix, the
residual correction of a classical controller (its middle replays that controller's episodes
exactly), and the one-line errors on a bad action, range or base."""

import numpy as np
import pytest

from vbc_trl.control.actions import ActionMap
from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.gains import AdaptiveGain
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout


def test_mix_action_is_the_share_itself_with_the_loops_gain():
    mix, gain = ActionMap("mix").command(np.array([[0.0], [0.25], [1.0]]))
    np.testing.assert_array_equal(mix, [0.0, 0.25, 1.0])
    assert gain is None and ActionMap("mix").size == 1


def test_gain_action_maps_the_share_into_the_range_with_the_fixed_mix():
    actions = ActionMap("gain", gain_min=0.5, gain_max=4.5, mix=0.3)
    mix, gain = actions.command(np.array([[0.0], [0.5], [1.0]]))
    assert mix == 0.3 and actions.size == 1
    np.testing.assert_allclose(gain, [0.5, 2.5, 4.5])


def test_mix_gain_action_reads_the_mix_then_the_gain():
    actions = ActionMap("mix_gain", gain_min=1.0, gain_max=3.0)
    mix, gain = actions.command(np.array([[0.2, 0.75], [0.9, 0.1]]))
    assert actions.size == 2
    np.testing.assert_array_equal(mix, [0.2, 0.9])
    np.testing.assert_allclose(gain, [2.5, 1.2])


BASE = "a-jm@adaptive:5.228:2.749:42.09"


def test_residual_action_scales_the_base_law_and_shifts_its_mix():
    actions = ActionMap("residual", gain_min=0.05, gain_max=8.0, base=BASE, residual_scale=4.0)
    assert actions.size == 2
    # shares 0.5: the base itself; 1: mix + 1 (clipped) and 4x the gain; 0.25: mix - 0.5, gain / 2
    mix, gain = actions.command(np.array([[0.5, 0.5], [1.0, 1.0], [0.25, 0.25]]))
    np.testing.assert_allclose(mix, [0.5, 1.0, 0.0])
    e1_inf = np.array([0.01, 0.3, 0.02])
    law = AdaptiveGain(5.228, 2.749, 42.09)(e1_inf)
    expected = np.clip(law * np.array([1.0, 4.0, 0.5]), 0.05, 8.0)
    np.testing.assert_allclose(gain(e1_inf, np.arange(3)), expected, rtol=1e-12)
    assert expected[1] == 8.0  # 4x the base is beyond gain_max here: clipped
    np.testing.assert_allclose(gain(e1_inf[1:], np.array([1, 2])), expected[1:], rtol=1e-12)


@pytest.mark.parametrize("scenario,base", [("hard", "d-jm@adaptive:2.651:1.231:60.31"),
                                           ("visp_random", BASE), ("paper", "c-jm@0.8")])
def test_the_middle_of_a_residual_action_is_the_base_controller(scenario, base):
    """Both columns at their middle (the TorchRL env's action 0) replay the base controller's
    numpy rollout bit for bit, disturbances on: a residual policy starts where the base is."""
    actions = ActionMap("residual", base=base)

    class Middle:
        def __call__(self, cycle):
            from vbc_trl.control.controllers import Command

            mix, gain = actions.command(np.full((len(cycle.mix), 2), 0.5))
            return Command(mix, gain)

    def episodes(controller):
        loop = make_loop(scenario, "analytic", 3, batch_size=4)
        try:
            return rollout(loop, controller)
        finally:
            loop.close()

    ours, theirs = episodes(Middle()), episodes(controller_from_name(base))
    assert [r.cycles for r in ours] == [r.cycles for r in theirs]
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a.twist, b.twist)
        np.testing.assert_array_equal(a.gain, b.gain)


@pytest.mark.parametrize("base,message", [
    ("", r"base='' is not allowed: a classical controller MIX@GAIN"),
    ("a-jm", r"base='a-jm' is not allowed: a classical controller MIX@GAIN.*without \+seq"),
    ("a-jm@adaptive:4:0.4:30+seq:4", r"without \+seq"),
    ("b-jm@1", r"base='b-jm@1' is not allowed"),
])
def test_a_residual_action_needs_a_classical_base(base, message):
    with pytest.raises(ValueError, match=message):
        ActionMap("residual", base=base)


@pytest.mark.parametrize("kwargs,message", [
    ({"action": "twist"}, "action='twist' is not allowed: choose one of mix, gain, mix_gain, residual"),
    ({"residual_scale": 1.0}, r"residual_scale=1.0 is not allowed: must be a number > 1"),
    ({"gain_min": -1.0}, r"gain_min=-1.0 is not allowed: must be a number >= 0"),
    ({"gain_min": 2.0, "gain_max": 2.0}, "gain_max=2.0 is not allowed: must be > gain_min=2.0"),
    ({"mix": 1.5}, r"mix=1.5 is not allowed: must be in \[0, 1\]"),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ActionMap(**kwargs)
