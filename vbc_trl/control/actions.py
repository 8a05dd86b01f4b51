"""What a policy's action commands, for every env that exposes the loop to a learner.

An action (``options.ACTIONS``) picks the Jacobian mix, the gain, or both: ``mix`` one
column, the mix, the gain the loop's; ``gain`` one column, the gain in
``[gain_min, gain_max]`` (1/s), the mix fixed at ``mix``; ``mix_gain`` two columns, the mix
then the gain. Each column arrives as a share in ``[0, 1]`` of its range; how an env gets
shares from its actions is its own: the TorchRL env squashes an unbounded action by eq. 16
(``atan(a) / pi + 0.5``, ``vbc_trl.control.mix``), the Gymnasium env maps a bounded one
linearly. Both then command the loop through ``ActionMap.command``, so they agree on what an
action means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import options


@dataclass(frozen=True)
class ActionMap:
    """The meaning of a policy's action columns (see the module docstring).

    Args:
        action: ``mix``, ``gain`` or ``mix_gain``.
        gain_min, gain_max: the gain's range (1/s), ``0 <= gain_min < gain_max``.
        mix: the fixed Jacobian mix of the ``gain`` action, in ``[0, 1]``.
    """

    action: str = "mix"
    gain_min: float = 0.05
    gain_max: float = 8.0
    mix: float = 1.0

    def __post_init__(self) -> None:
        options.choice("action", self.action, options.ACTIONS)
        low = options.number("gain_min", self.gain_min, low=0.0)
        high = options.number("gain_max", self.gain_max)
        if high <= low:
            raise options.OptionError(
                f"gain_max={self.gain_max!r} is not allowed: must be > gain_min={self.gain_min!r}"
            )
        options.number("mix", self.mix, low=0.0, high=1.0)

    @property
    def size(self) -> int:
        """Columns of an action: 2 for ``mix_gain``, else 1."""
        return 2 if self.action == "mix_gain" else 1

    def command(self, shares: np.ndarray) -> tuple[np.ndarray | float, np.ndarray | None]:
        """``(mix, gain)`` for ``ServoLoop.step`` from the shares ``(B, size)`` in ``[0, 1]``:
        the mix ``(B,)`` (or the fixed ``mix``) and the gain ``(B,)`` (``None``: the loop's)."""
        shares = np.asarray(shares, dtype=np.float64)
        if self.action == "mix":
            return shares[:, 0], None
        gain = self.gain_min + (self.gain_max - self.gain_min) * shares[:, -1]
        return (shares[:, 0] if self.action == "mix_gain" else self.mix), gain
