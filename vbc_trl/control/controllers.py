"""Classical controllers for the numpy rollouts (``vbc_trl.control.rollout``): callables that
read the loop's current ``Cycle`` and return a ``Command``, each robot's Jacobian mix and the
gain law.

* ``Classical``: a fixed mix and a fixed gain law, by name ``MIX[@GAIN][+seq:MU]``
  (``controller_from_name``): MIX is ``c-jm`` (x = 1, CURRENT), ``d-jm`` (x = 0, DESIRED),
  ``a-jm`` (x = 0.5, MEAN) or ``const:<x>``; GAIN a constant gain (1/s) or
  ``adaptive:L0:LINF:SLOPE`` (ViSP's ``vpAdaptiveGain``), the loop's gain when left out;
  ``+seq:MU`` adds continuous sequencing. Examples: ``c-jm``, ``c-jm@0.5``,
  ``c-jm@adaptive:4:0.4:30``, ``c-jm@adaptive:4:0.4:30+seq:4``.
* ``MixSchedule``: per robot, a piecewise-constant ``x(t)`` (the oracle's schedules).

The mixes are those the TorchRL policies of the same name apply (``mix.applied_mix``), so a
numpy rollout and a TorchRL rollout of one controller give the same episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .gains import AdaptiveGain, ConstantGain
from .loop import Cycle
from .mix import applied_mix, mix_from_name

_ALLOWED = ("MIX[@GAIN][+seq:MU] with MIX c-jm, d-jm, a-jm or const:<x in [0,1]>, GAIN a number "
            ">= 0 or adaptive:L0:LINF:SLOPE, MU > 0")


@dataclass(frozen=True)
class Command:
    """What a controller chooses for every robot of one cycle: the mix ``(B,)``, the gain
    (``None``: the loop's; a number, one per robot, or a gain law of ``||e1||_inf``) and
    continuous sequencing's ``mu`` (``None``: none)."""

    mix: np.ndarray
    gain: object = None
    mu: float | None = None


class Classical:
    """The constant Jacobian mix ``x`` with the gain law ``gain`` for every robot and cycle;
    ``x`` a number, or one per robot of the batch (as the gain law's parameters can be), so
    that a batch can run many candidate controllers at once (``vbc_trl.evaluation.tuning``)."""

    def __init__(self, x: float | np.ndarray, gain: ConstantGain | AdaptiveGain | None = None,
                 mu: float | None = None) -> None:
        scalar = np.ndim(x) == 0
        self.x = float(x) if scalar else np.asarray(x, dtype=np.float64)
        self.mix = float(applied_mix(self.x)) if scalar else applied_mix(self.x)
        self.gain = gain.value if isinstance(gain, ConstantGain) else gain
        self.mu = mu

    def __call__(self, cycle: Cycle) -> Command:
        return Command(np.broadcast_to(self.mix, (len(cycle.mix),)).copy(), self.gain, self.mu)


class ValueSchedule:
    """Robot ``b`` applies ``values[b, k]`` during cycles ``k * segment .. (k + 1) * segment -
    1``, and the last value after the schedule's end: ``values`` ``(B, S, 1)`` mixes, or
    ``(B, S, 4)`` mixes and adaptive gains ``(L0, LINF, SLOPE)`` (a constant gain ``g`` is
    ``(g, g, 1)``), as applied (no further mapping)."""

    def __init__(self, values: np.ndarray, segment: int) -> None:
        self.values = np.asarray(values, dtype=np.float64)
        self.segment = int(segment)

    def __call__(self, cycle: Cycle) -> Command:
        index = np.minimum(cycle.measurement.cycle // self.segment, self.values.shape[1] - 1)
        row = self.values[np.arange(len(index)), index]
        if row.shape[1] == 1:
            return Command(row[:, 0])
        return Command(row[:, 0], AdaptiveGain(row[:, 1], row[:, 2], row[:, 3]))


class MixSchedule(ValueSchedule):
    """Robot ``b`` applies the mix ``schedules[b, k]`` (``(B, S)``) in segment ``k``, as the
    TorchRL policy of that mix does (``mix.applied_mix``)."""

    def __init__(self, schedules: np.ndarray, segment: int) -> None:
        super().__init__(applied_mix(np.atleast_2d(schedules))[..., None], segment)


def _number(text: str, what: str, name: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ValueError(f"cannot parse the {what} {text!r} in controller name {name!r}; allowed: {_ALLOWED}")
    return value


def parse_gain(text: str, name: str) -> ConstantGain | AdaptiveGain:
    """The gain law of a name's ``@GAIN`` part: a number, or ``adaptive:L0:LINF:SLOPE``."""
    if text.startswith("adaptive:"):
        parts = text.split(":")[1:]
        if len(parts) != 3:
            raise ValueError(f"adaptive gain {text!r} in controller name {name!r} needs three numbers "
                             f"L0:LINF:SLOPE; allowed: {_ALLOWED}")
        return AdaptiveGain(*(_number(p, "adaptive gain", name) for p in parts))
    value = _number(text, "gain", name)
    if value < 0:
        raise ValueError(f"gain {text!r} in controller name {name!r} is not allowed: must be >= 0")
    return ConstantGain(value)


def controller_from_name(name: str) -> Classical:
    """The classical controller ``name`` stands for (see the module doc); raises
    ``ValueError`` naming what is wrong and what is allowed."""
    text, mu = name, None
    if "+" in text:
        text, _, seq = text.partition("+")
        if not seq.startswith("seq:"):
            raise ValueError(f"cannot parse {'+' + seq!r} in controller name {name!r}; allowed: {_ALLOWED}")
        mu = _number(seq[len("seq:"):], "sequencing mu", name)
        if mu <= 0:
            raise ValueError(f"sequencing mu {mu:g} in controller name {name!r} is not allowed: must be > 0")
    mix_text, at, gain_text = text.partition("@")
    if at and not gain_text:
        raise ValueError(f"controller name {name!r} has an empty @GAIN; allowed: {_ALLOWED}")
    gain = parse_gain(gain_text, name) if at else None
    if mu is not None and gain is None:
        raise ValueError(f"controller name {name!r}: +seq needs a gain (@GAIN); allowed: {_ALLOWED}")
    return Classical(mix_from_name(mix_text), gain, mu)
