"""What the controller knows after a reset or a step of the simulator, for all B robots, and
its state as arrays (``vbc_trl.sim.state``)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .reductions import axis_all
from .state import array


@dataclass
class Measurement:
    """What the controller knows after a reset or a step, for all B robots."""

    s: np.ndarray  # (B, N, 2) measured (delayed, noisy) features
    depth: np.ndarray  # (B, N)
    found: np.ndarray  # (B, N) markers visible in the newest image
    pose: np.ndarray  # (B, 3)
    twist: np.ndarray  # (B, 3) executed body twist of the last cycle
    error_px: np.ndarray  # (B,) mean over markers of |s_i - s*_i|
    cycle: np.ndarray  # (B,)
    #: (B,) a marker left the image or was not found, or a depth the controller gets is not
    #: finite and > 0 (sensor noise), so that the servo law always has what it needs
    lost: np.ndarray
    success: np.ndarray  # (B,) error under threshold for hold_cycles cycles
    truncated: np.ndarray  # (B,) max_steps reached without success or loss

    @property
    def measured(self) -> np.ndarray:
        """``(B,)`` whether every feature and depth is a number: the servo law can run."""
        finite_s, finite_depth = np.isfinite(self.s), np.isfinite(self.depth)
        if finite_s.all() and finite_depth.all():
            return np.ones(len(finite_depth), dtype=bool)
        return axis_all(axis_all(finite_s, -1) & finite_depth, -1)

    @staticmethod
    def state_spec(batch_size: int, num_markers: int, pose_dim: int, twist_dim: int) -> dict:
        """The entries of ``state_dict`` for B robots of N markers."""
        B, N = batch_size, num_markers
        return {
            "s": array(np.float64, B, N, 2), "depth": array(np.float64, B, N), "found": array(np.bool_, B, N),
            "pose": array(np.float64, B, pose_dim), "twist": array(np.float64, B, twist_dim),
            "error_px": array(np.float64, B), "cycle": array(np.int64, B, low=0),
            "lost": array(np.bool_, B), "success": array(np.bool_, B), "truncated": array(np.bool_, B),
        }

    def state_dict(self) -> dict:
        return {f.name: getattr(self, f.name).copy() for f in fields(self)}

    @classmethod
    def from_state(cls, state: dict) -> Measurement:
        """The measurement of ``state``, a ``state_dict`` checked against ``state_spec``."""
        return cls(**{f.name: state[f.name].copy() for f in fields(cls)})
