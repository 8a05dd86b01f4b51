"""Servo gains: the constant gain, ViSP's adaptive gain and continuous sequencing.

The gain multiplies ``e1 = pinv(J) e``, the velocity-sized direction of the servo law
(``vbc_trl.control.law``). ViSP's ``vpAdaptiveGain(gain_at_zero, gain_at_infinity,
slope_at_zero)`` is

    lambda(x) = a exp(-b x) + c,  a = lambda(0) - lambda(inf),  b = slope(0) / a,  c = lambda(inf)

evaluated at ``x = ||e1||_inf`` (``vpServo::computeControlLaw`` calls ``lambda(e1)``; the
infinity norm is of ``pinv(J) e``, not of ``e``). Continuous sequencing (``computeControlLaw(t)``)
subtracts the decaying first command, ``v = -lambda (e1 - e1(0) exp(-mu t))``, so the twist
starts from zero instead of jumping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ConstantGain:
    """``lambda(x) = value``."""

    value: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value >= 0):
            raise ValueError(f"gain={self.value!r} is not allowed: the servo gain must be >= 0")

    def __call__(self, e1_inf: np.ndarray) -> np.ndarray:
        return np.full(np.shape(e1_inf), float(self.value))


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's ``vpAdaptiveGain(gain_at_zero, gain_at_infinity, slope_at_zero)``."""

    gain_at_zero: float
    gain_at_infinity: float
    slope_at_zero: float

    def __post_init__(self) -> None:
        values = (self.gain_at_zero, self.gain_at_infinity, self.slope_at_zero)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"adaptive gain {values!r} is not allowed: L0, LINF and SLOPE must be > 0")
        if self.gain_at_zero < self.gain_at_infinity:
            raise ValueError(f"adaptive gain L0={self.gain_at_zero:g} < LINF={self.gain_at_infinity:g} "
                             "is not allowed: the gain at zero must be at least the gain at infinity")

    def __call__(self, e1_inf: np.ndarray) -> np.ndarray:
        a = self.gain_at_zero - self.gain_at_infinity
        if a == 0.0:
            return np.full(np.shape(e1_inf), float(self.gain_at_infinity))
        b = self.slope_at_zero / a
        return a * np.exp(-b * np.asarray(e1_inf, dtype=np.float64)) + self.gain_at_infinity


def sequencing_term(e1_initial: np.ndarray, mu: float, t: np.ndarray) -> np.ndarray:
    """``e1(0) exp(-mu t)`` per robot: what continuous sequencing subtracts from ``e1``."""
    return e1_initial * np.exp(-mu * np.asarray(t, dtype=np.float64))[..., None]
