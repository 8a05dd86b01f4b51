"""The classical controllers: a fixed mix for every robot and cycle, and per-robot schedules
switching at segment boundaries, with the mixes the TorchRL policies apply."""

import numpy as np
import pytest

from vbc_trl.control.controllers import FixedMix, MixSchedule, controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.mix import applied_mix


def test_fixed_mix_by_name():
    loop = make_loop("random", "analytic", batch_size=3)
    cycle = loop.reset()
    np.testing.assert_array_equal(controller_from_name("c-jm")(cycle), np.full(3, applied_mix(1.0)))
    assert controller_from_name("c-jm")(cycle)[0] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(FixedMix(0.3)(cycle), np.full(3, applied_mix(0.3)))
    with pytest.raises(ValueError, match="unknown policy name"):
        controller_from_name("x-jm")


def test_schedules_switch_at_segments_and_hold_the_last_value():
    loop = make_loop("random", "analytic", batch_size=2)
    schedule = MixSchedule(np.array([[0.0, 1.0, 0.5], [1.0, 0.0, 0.2]]), segment=2)
    cycle = loop.reset()
    seen = []
    for _ in range(8):
        mix = schedule(cycle)
        seen.append(mix.copy())
        cycle = loop.step(mix)
    seen = np.array(seen)
    np.testing.assert_allclose(seen[:, 0], [0, 0, 1, 1, 0.5, 0.5, 0.5, 0.5], atol=1e-7)
    np.testing.assert_allclose(seen[:, 1], [1, 1, 0, 0, 0.2, 0.2, 0.2, 0.2], atol=1e-7)
