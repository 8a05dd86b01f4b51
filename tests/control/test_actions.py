"""What an action commands: the columns, the closed-form gain of a share, the fixed mix, and
the one-line errors on a bad action or range."""

import numpy as np
import pytest

from vbc_trl.control.actions import ActionMap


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


@pytest.mark.parametrize("kwargs,message", [
    ({"action": "twist"}, "action='twist' is not allowed: choose one of mix, gain, mix_gain"),
    ({"gain_min": -1.0}, r"gain_min=-1.0 is not allowed: must be a number >= 0"),
    ({"gain_min": 2.0, "gain_max": 2.0}, "gain_max=2.0 is not allowed: must be > gain_min=2.0"),
    ({"mix": 1.5}, r"mix=1.5 is not allowed: must be in \[0, 1\]"),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ActionMap(**kwargs)
