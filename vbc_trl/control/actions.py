"""What a policy's action commands, for every env that exposes the loop to a learner.

An action (``options.ACTIONS``) picks the Jacobian mix, the gain, or both: ``mix`` one
column, the mix, the gain the loop's; ``gain`` one column, the gain in
``[gain_min, gain_max]`` (1/s), the mix fixed at ``mix``; ``mix_gain`` two columns, the mix
then the gain; ``residual`` two columns that correct the classical controller ``base``
(``MIX@GAIN``, ``vbc_trl.control.controllers``), with ``u = 2 share - 1`` in ``[-1, 1]``: the
mix ``clip(x_base + u_0, 0, 1)`` and the gain ``clip(lambda_base(||e1||_inf) *
residual_scale ** u_1, gain_min, gain_max)``, so the middle of both ranges (``u = 0``) is the
base controller itself, the starting point of residual policy learning (Silver et al. 2018,
*Residual Policy Learning*). Each column arrives as a share in ``[0, 1]`` of its range; how an env gets
shares from its actions is its own: the TorchRL env squashes an unbounded action by eq. 16
(``atan(a) / pi + 0.5``, ``vbc_trl.control.mix``), the Gymnasium env maps a bounded one
linearly. Both then command the loop through ``ActionMap.command``, so they agree on what an
action means.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..store import options
from .controllers import controller_from_name
from .gains import AdaptiveGain, ConstantGain, ScaledGain


@dataclass(frozen=True)
class ActionMap:
    """The meaning of a policy's action columns (see the module docstring).

    Args:
        action: ``mix``, ``gain``, ``mix_gain`` or ``residual``.
        gain_min, gain_max: the gain's range (1/s), ``0 <= gain_min < gain_max``.
        mix: the fixed Jacobian mix of the ``gain`` action, in ``[0, 1]``.
        base: the classical controller a ``residual`` action corrects, ``MIX@GAIN`` (no
            continuous sequencing).
        residual_scale: how far a ``residual`` action scales the base gain, ``> 1``: by a
            factor in ``[1 / residual_scale, residual_scale]``.
    """

    action: str = "mix"
    gain_min: float = 0.05
    gain_max: float = 8.0
    mix: float = 1.0
    base: str = ""
    residual_scale: float = 4.0
    _base: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        options.choice("action", self.action, options.ACTIONS)
        low = options.number("gain_min", self.gain_min, low=0.0)
        high = options.number("gain_max", self.gain_max)
        if high <= low:
            raise options.OptionError(
                f"gain_max={self.gain_max!r} is not allowed: must be > gain_min={self.gain_min!r}"
            )
        options.number("mix", self.mix, low=0.0, high=1.0)
        options.number("residual_scale", self.residual_scale, low=1.0, low_open=True)
        if self.action == "residual":
            object.__setattr__(self, "_base", residual_base(self.base))

    @property
    def size(self) -> int:
        """Columns of an action: 2 for ``mix_gain`` and ``residual``, else 1."""
        return 2 if self.action in ("mix_gain", "residual") else 1

    def command(self, shares: np.ndarray) -> tuple[np.ndarray | float, np.ndarray | None]:
        """``(mix, gain)`` for ``ServoLoop.step`` from the shares ``(B, size)`` in ``[0, 1]``:
        the mix ``(B,)`` (or the fixed ``mix``) and the gain: ``(B,)``, ``None`` (the loop's),
        or for ``residual`` the scaled base law (``ScaledGain``) the loop evaluates."""
        shares = np.asarray(shares, dtype=np.float64)
        if self.action == "mix":
            return shares[:, 0], None
        if self.action == "residual":
            base_mix, base_gain = self._base
            u = 2.0 * shares - 1.0
            factor = self.residual_scale ** u[:, 1]
            return np.clip(base_mix + u[:, 0], 0.0, 1.0), ScaledGain(base_gain, factor, self.gain_min, self.gain_max)
        gain = self.gain_min + (self.gain_max - self.gain_min) * shares[:, -1]
        return (shares[:, 0] if self.action == "mix_gain" else self.mix), gain


def residual_base(name: str, key: str = "base") -> tuple[float, ConstantGain | AdaptiveGain]:
    """The mix and the gain law of the classical controller ``name`` (``MIX@GAIN``), the base
    of a ``residual`` action; an ``OptionError`` naming ``key``, the value and what is allowed
    otherwise."""
    allowed = "a classical controller MIX@GAIN, e.g. a-jm@adaptive:5.228:2.749:42.09 or d-jm@1.3"
    try:
        base = controller_from_name(str(name))
    except ValueError as err:
        raise options.OptionError(f"{key}={name!r} is not allowed: {allowed} ({err})") from None
    if base.gain is None or base.mu is not None:
        raise options.OptionError(f"{key}={name!r} is not allowed: {allowed}, without +seq")
    return base.mix, base.gain if callable(base.gain) else ConstantGain(base.gain)
