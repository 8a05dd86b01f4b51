"""The state of a ``ServoSimulator`` as plain data (``vbc_trl.sim.state``): what its next
cycle depends on beyond its config, so that a simulator built from the same config and given
this state goes on bit-identically.

That is every robot's pose, executed twist, cycle and success count, its last measurement
and the fresh features under it, and the state of its motion model, actuation and sensor
stages and random streams, under the names ``motion.``, ``actuation.``, ``sensor.`` and
``streams.``; and whether a fixed start has been checked (``fixed_start_seen``, the one
scalar). A PyBullet scene's state is not data, so only a simulator without scenes (analytic
features with the ``kinematic`` or ``free_camera`` model) has one.
"""

from __future__ import annotations

import numpy as np

from .features import Features
from .measurement import Measurement
from .state import array, check_state, part, prefixed, scalar

_FEATURES = ("s", "depth", "found")


class SimulatorState:
    """``state_spec``, ``state_dict`` and ``load_state_dict`` of ``ServoSimulator``, its
    subclass (see the module doc)."""

    @property
    def capturable(self) -> bool:
        """Whether ``state_dict`` can capture this simulator: it has no PyBullet scene."""
        return not self.scenes

    def _parts(self) -> dict:
        return {"motion": self.motion, "actuation": self.actuation, "sensor": self.sensor, "streams": self.streams}

    def _check_capturable(self) -> None:
        if not self.capturable:
            raise ValueError(f"a simulator of {self.config.features} features and {self.config.motion} motion has "
                             "PyBullet scenes, whose state is not data: only analytic features with the kinematic "
                             "or free_camera model have a state")

    def state_spec(self) -> dict:
        """The entries of ``state_dict``, each with its dtype, shape and bounds."""
        self._check_capturable()
        B, N, D, P = self.batch_size, self._num_markers, self._twist_dim, self.motion.pose_dim
        measurement = Measurement.state_spec(B, N, P, D)
        spec = {
            "pose": array(np.float64, B, P), "twist": array(np.float64, B, D),
            "cycle": array(np.int64, B, low=0), "hold": array(np.int64, B, low=0),
            "fixed_start_seen": scalar(bool),
            **prefixed("fresh", {name: measurement[name] for name in _FEATURES}),
            **prefixed("measurement", measurement),
        }
        for name, stage in self._parts().items():
            spec.update(prefixed(name, stage.state_spec()))
        return spec

    def state_dict(self) -> dict:
        """The simulator's state (after its first reset; there is none before)."""
        self._check_capturable()
        if self.measurement is None:
            raise ValueError("a simulator has no state before its first reset: reset it first")
        state = {
            "pose": self.pose.copy(), "twist": self.twist.copy(), "cycle": self.cycle.copy(),
            "hold": self.hold.copy(), "fixed_start_seen": bool(self._fixed_start_seen),
            **prefixed("fresh", {name: getattr(self._fresh, name).copy() for name in _FEATURES}),
            **prefixed("measurement", self.measurement.state_dict()),
        }
        for name, stage in self._parts().items():
            state.update(prefixed(name, stage.state_dict()))
        return state

    def load_state_dict(self, state: dict) -> None:
        """Go on from ``state`` (a ``state_dict`` of a simulator of the same config and batch
        size); raises ``ValueError`` naming the first entry that is not the spec's, before
        anything changes."""
        check_state(state, self.state_spec(), "simulator state")
        self.pose, self.twist = state["pose"].copy(), state["twist"].copy()
        self.cycle, self.hold = state["cycle"].copy(), state["hold"].copy()
        self._fixed_start_seen = state["fixed_start_seen"]
        self._fresh = Features(*(state[f"fresh.{name}"].copy() for name in _FEATURES))
        self.measurement = Measurement.from_state(part(state, "measurement"))
        for name, stage in self._parts().items():
            stage.load_state_dict(part(state, name))
