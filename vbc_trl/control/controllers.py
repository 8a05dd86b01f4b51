"""Classical controllers for the numpy rollouts (``vbc_trl.control.rollout``): callables that
read the loop's current ``Cycle`` and return each robot's Jacobian mix.

* ``FixedMix``: the paper's fixed Jacobians, C-JM (``x = 1``), D-JM (``x = 0``), A-JM
  (``x = 0.5``), and any constant mix (``const:<x>``), by name with ``controller_from_name``;
* ``MixSchedule``: per robot, a piecewise-constant ``x(t)`` (the oracle's schedules).

The mixes are those the TorchRL policies of the same name apply (``mix.applied_mix``), so a
numpy rollout and a TorchRL rollout of one controller give the same episodes.
"""

from __future__ import annotations

import numpy as np

from .loop import Cycle
from .mix import applied_mix, mix_from_name


class FixedMix:
    """The constant Jacobian mix ``x`` for every robot and cycle."""

    def __init__(self, x: float) -> None:
        self.x = float(x)
        self.mix = float(applied_mix(self.x))

    def __call__(self, cycle: Cycle) -> np.ndarray:
        return np.full(len(cycle.mix), self.mix)


class MixSchedule:
    """Robot ``b`` applies ``schedules[b, k]`` during cycles ``k * segment .. (k + 1) *
    segment - 1``, and the last value after the schedule's end."""

    def __init__(self, schedules: np.ndarray, segment: int) -> None:
        self.mixes = applied_mix(np.atleast_2d(schedules))
        self.segment = int(segment)

    def __call__(self, cycle: Cycle) -> np.ndarray:
        index = np.minimum(cycle.measurement.cycle // self.segment, self.mixes.shape[1] - 1)
        return self.mixes[np.arange(len(index)), index]


def controller_from_name(name: str) -> FixedMix:
    """The fixed controller ``name`` stands for (``mix.mix_from_name``: ``c-jm``, ``d-jm``,
    ``a-jm`` or ``const:<x>``); raises ``ValueError`` on a bad name."""
    return FixedMix(mix_from_name(name))
