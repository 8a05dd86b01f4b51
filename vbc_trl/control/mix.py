"""The paper's eq. 16: an unbounded policy action ``a`` picks the Jacobian mix
``x = atan(a) / pi + 0.5`` in ``(0, 1)``; the same bounded map picks the TorchRL env's gain
as a share of ``(gain_min, gain_max)`` (``vbc_trl.control.actions``).

A fixed mix ``c`` is written as the action ``tan(pi (c - 0.5))``, clipped to ``+-MAX_ACTION``
so that ``c = 0`` and ``c = 1`` stay finite: ``atan(1e12) / pi + 0.5`` is ``1 - 3e-13``.
"""

from __future__ import annotations

import math

import numpy as np

MAX_ACTION = 1e12
#: the paper's fixed Jacobians: current (C-JM), desired (D-JM) and average (A-JM)
NAMED_MIXES = {"c-jm": 1.0, "d-jm": 0.0, "a-jm": 0.5}
_CONST_PREFIX = "const:"
_ALLOWED_NAMES = "c-jm, d-jm, a-jm, const:<x in [0,1]>"


def action_to_mix(action):
    """Eq. 16, elementwise, for numpy arrays or floats (computed in float64)."""
    return np.arctan(np.asarray(action, dtype=np.float64)) / math.pi + 0.5


def mix_to_action(mix: float) -> float:
    """The action whose eq. 16 image is ``mix`` (``0 <= mix <= 1``)."""
    if not 0.0 <= mix <= 1.0:
        raise ValueError(f"x={mix!r} is not allowed: the Jacobian mix must lie in [0, 1]")
    return float(np.clip(math.tan(math.pi * (mix - 0.5)), -MAX_ACTION, MAX_ACTION))


def applied_mix(x) -> np.ndarray:
    """The mix a fixed policy of mix ``x`` applies through the TorchRL path: ``x`` written as a
    float32 action (``mix_to_action``), mapped back by eq. 16. Exactly 0.5 for 0.5, within
    3.2e-13 of 0 and 1 (the clipped actions), within float32 resolution of ``x`` otherwise."""
    x = np.asarray(x, dtype=np.float64)
    actions = np.vectorize(mix_to_action, otypes=[np.float64])(x).astype(np.float32)
    return action_to_mix(actions)


def mix_from_name(name: str) -> float:
    """The fixed mix a policy name stands for: ``c-jm`` (1), ``d-jm`` (0), ``a-jm`` (0.5) or
    ``const:<x>``.

    Raises:
        ValueError: on an unknown name, an unparsable ``<x>`` or ``<x>`` outside ``[0, 1]``.
    """
    if name in NAMED_MIXES:
        return NAMED_MIXES[name]
    if not name.startswith(_CONST_PREFIX):
        raise ValueError(f"unknown policy name {name!r}; allowed: {_ALLOWED_NAMES}")
    text = name[len(_CONST_PREFIX) :]
    try:
        mix = float(text)
    except ValueError:
        raise ValueError(
            f"cannot parse the mix {text!r} in policy name {name!r}; allowed: {_ALLOWED_NAMES}"
        ) from None
    if not 0.0 <= mix <= 1.0:
        raise ValueError(
            f"mix {text!r} in policy name {name!r} is outside [0, 1]; allowed: {_ALLOWED_NAMES}"
        )
    return mix
