"""Servo gains: the constant gain, ViSP's adaptive gain and continuous sequencing.

The gain multiplies ``e1 = pinv(J) e``, the velocity-sized direction of the servo law
(``vbc_trl.control.law``). ViSP's ``vpAdaptiveGain(gain_at_zero, gain_at_infinity,
slope_at_zero)`` is

    lambda(x) = a exp(-b x) + c,  a = lambda(0) - lambda(inf),  b = slope(0) / a,  c = lambda(inf)

evaluated at ``x = ||e1||_inf`` (``vpServo::computeControlLaw`` calls ``lambda(e1)``; the
infinity norm is of ``pinv(J) e``, not of ``e``). Continuous sequencing (``computeControlLaw(t)``)
subtracts the decaying first command, ``v = -lambda (e1 - e1(0) exp(-mu t))``, so the twist
starts from zero instead of jumping.

A gain law is called as ``law(e1_inf, robots)``: ``e1_inf`` ``(k,)`` of the robots ``robots``
``(k,)`` of the batch. Its parameters are numbers, or one per robot of the batch, so a batch
can run many candidate laws at once (``vbc_trl.evaluation.tuning``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _per_robot(value, robots) -> np.ndarray:
    """A parameter (a number, or one per robot of the batch) for the robots ``robots``."""
    value = np.asarray(value, dtype=np.float64)
    return value if value.ndim == 0 else value[robots]


@dataclass(frozen=True)
class ConstantGain:
    """``lambda(x) = value``."""

    value: float | np.ndarray

    def __post_init__(self) -> None:
        value = np.asarray(self.value, dtype=np.float64)
        if not (np.all(np.isfinite(value)) and np.all(value >= 0)):
            raise ValueError(f"gain={self.value!r} is not allowed: the servo gain must be >= 0")

    def __call__(self, e1_inf: np.ndarray, robots=slice(None)) -> np.ndarray:
        return np.broadcast_to(_per_robot(self.value, robots), np.shape(e1_inf)).astype(np.float64)


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's ``vpAdaptiveGain(gain_at_zero, gain_at_infinity, slope_at_zero)``."""

    gain_at_zero: float | np.ndarray
    gain_at_infinity: float | np.ndarray
    slope_at_zero: float | np.ndarray

    def __post_init__(self) -> None:
        values = [np.asarray(v, dtype=np.float64) for v in
                  (self.gain_at_zero, self.gain_at_infinity, self.slope_at_zero)]
        if not all(np.all(np.isfinite(v)) and np.all(v > 0) for v in values):
            raise ValueError(f"adaptive gain ({self.gain_at_zero!r}, {self.gain_at_infinity!r}, "
                             f"{self.slope_at_zero!r}) is not allowed: L0, LINF and SLOPE must be > 0")
        if np.any(values[0] < values[1]):
            raise ValueError(f"adaptive gain L0={self.gain_at_zero:g} < LINF={self.gain_at_infinity:g} "
                             "is not allowed: the gain at zero must be at least the gain at infinity")

    def __call__(self, e1_inf: np.ndarray, robots=slice(None)) -> np.ndarray:
        zero = _per_robot(self.gain_at_zero, robots)
        infinity = _per_robot(self.gain_at_infinity, robots)
        a = zero - infinity
        b = _per_robot(self.slope_at_zero, robots) / np.where(a == 0.0, 1.0, a)
        value = a * np.exp(-b * np.asarray(e1_inf, dtype=np.float64)) + infinity
        return np.broadcast_to(value, np.shape(e1_inf)).astype(np.float64)


@dataclass(frozen=True)
class ScaledGain:
    """``clip(base(x) * factor, low, high)``: a gain law ``base`` scaled per robot by ``factor``
    (a number, or one per robot of the batch) and kept inside ``[low, high]``; what a
    ``residual`` action commands (``vbc_trl.control.actions``)."""

    base: ConstantGain | AdaptiveGain
    factor: float | np.ndarray
    low: float
    high: float

    def __call__(self, e1_inf: np.ndarray, robots=slice(None)) -> np.ndarray:
        value = self.base(e1_inf, robots) * _per_robot(self.factor, robots)
        return np.clip(value, self.low, self.high)


def sequencing_term(e1_initial: np.ndarray, mu: float, t: np.ndarray) -> np.ndarray:
    """``e1(0) exp(-mu t)`` per robot: what continuous sequencing subtracts from ``e1``."""
    return e1_initial * np.exp(-mu * np.asarray(t, dtype=np.float64))[..., None]
