"""What stands between the servo law and the robot: actuation limits and lag, camera latency,
sensor noise, depth errors and wheel slip, as small vectorised stages shared by every motion
model.

Defaults follow a KUKA youBot omnidirectional base and a Kinect-class RGB-D camera; the
sources and the choices they left open are listed in ``docs/dynamics.md``. The stages draw no
random numbers themselves: each cycle hands them standard normals (``CycleNoise``) from the
robots' own streams (``vbc_trl.sim.streams``), so their output is a function of their input.
What they carry from one cycle to the next is their state (``state_dict``, arrays with the
robot as their leading axis; ``vbc_trl.sim.state``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from ..store.options import dynamics_switch
from .state import ArraysState, array


@dataclass(frozen=True)
class DynamicsConfig:
    """Each effect is on by default; ``DynamicsConfig.ideal()`` turns them all off."""

    max_linear_speed: float = 0.8  # m/s, youBot datasheet
    max_angular_speed: float = 1.0  # rad/s
    max_linear_accel: float = 1.0  # m/s^2
    max_angular_accel: float = 2.0  # rad/s^2
    latency_cycles: int = 1  # camera-to-command delay, in control cycles
    pixel_noise_std: float = 0.5  # px, on each centroid coordinate
    depth_noise_std: float = 0.01  # m, on each marker depth
    slip_std: float = 0.05  # relative, per axis and cycle: executed = commanded * (1 + eps)
    #: The rendered contour extractor's own centroid error, added in analytic mode only, so
    #: that a policy trained there meets the features it will see on rendered images
    #: (docs/geometry.md: 0.05 px mean distance at 320x240).
    extractor_noise_px: float = 0.05
    #: Time constant (s) of a first-order actuator lag: each cycle the executed twist moves
    #: ``1 - exp(-dt / lag_s)`` of the way to the command (0: no lag).
    lag_s: float = 0.0
    #: Relative error of the depth the controller gets, drawn per episode and robot from
    #: ``uniform(-depth_error, depth_error)`` (a miscalibrated depth; 0: none).
    depth_error: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if np.isnan(value) or value < 0:
                raise ValueError(
                    f"dynamics.{f.name}={value!r} is not allowed: must be >= 0 (inf for no limit)"
                )
        if self.depth_error >= 1:
            raise ValueError(
                f"dynamics.depth_error={self.depth_error!r} is not allowed: must be < 1 (the depth "
                f"scale 1 +- depth_error must stay > 0)"
            )
        if int(self.latency_cycles) != self.latency_cycles:
            raise ValueError(
                f"dynamics.latency_cycles={self.latency_cycles!r} is not allowed: must be an integer"
            )

    @classmethod
    def ideal(cls) -> DynamicsConfig:
        """No limits, latency, noise or slip: the textbook kinematic loop."""
        inf = float("inf")
        return cls(inf, inf, inf, inf, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_option(cls, value) -> DynamicsConfig:
        """The dynamics an option names: ``on`` (the defaults; also ``True`` or ``None``),
        ``off`` (``ideal``; also ``False``), a dict of fields, or a ``DynamicsConfig``."""
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            return cls(**value)
        if value is None:
            return cls()
        return cls() if dynamics_switch(value, "dynamics") == "on" else cls.ideal()


@dataclass(frozen=True)
class CycleNoise:
    """The standard normals of one control cycle for k robots of N markers and twists of D
    components: ``slip (k, D)``,
    ``extractor (k, N, 2)`` (analytic features only), ``pixel (k, N, 2)``, ``depth (k, N)``."""

    slip: np.ndarray
    extractor: np.ndarray
    pixel: np.ndarray
    depth: np.ndarray

    @staticmethod
    def width(num_markers: int, twist_dim: int = 3) -> int:
        """Normals per robot and cycle."""
        return int(twist_dim) + 5 * int(num_markers)

    @classmethod
    def from_rows(cls, rows: np.ndarray, num_markers: int, twist_dim: int = 3) -> CycleNoise:
        """Split rows ``(k, width)`` of a noise stream into the cycle's draws."""
        k, n, d = rows.shape[0], int(num_markers), int(twist_dim)
        return cls(
            slip=rows[:, :d],
            extractor=rows[:, d : d + 2 * n].reshape(k, n, 2),
            pixel=rows[:, d + 2 * n : d + 4 * n].reshape(k, n, 2),
            depth=rows[:, d + 4 * n :],
        )


class ActuationStage(ArraysState):
    """Turns commanded twists ``(B, D)`` into executed ones: the platform's speed limits
    (``saturate(v, linear, angular)`` of its motion model), the actuator lag and the
    acceleration limits against the last executed twist, then multiplicative slip.
    ``linear_axes`` ``(D,)`` marks the linear components (the others are angular). Its state
    is the last executed twist ``(B, D)``, before slip."""

    state_arrays = ("previous",)

    def __init__(self, config: DynamicsConfig, batch_size: int, dt: float, *, saturate,
                 linear_axes: np.ndarray) -> None:
        self.config = config
        self.dt = float(dt)
        self.saturate = saturate
        linear_axes = np.asarray(linear_axes, dtype=bool)
        self.previous = np.zeros((batch_size, len(linear_axes)))
        c = config
        step = np.where(linear_axes, c.max_linear_accel, c.max_angular_accel) * self.dt  # per cycle
        self._step = np.tile(step, (batch_size, 1))  # one row per robot: no broadcast each cycle
        self._lag = 1.0 - np.exp(-self.dt / c.lag_s) if c.lag_s > 0 else None

    def reset(self, mask: np.ndarray) -> None:
        self.previous[mask] = 0.0

    def __call__(self, command: np.ndarray, slip_normals: np.ndarray) -> np.ndarray:
        """Executed twists for ``command`` ``(B, D)``; ``slip_normals`` ``(B, D)``."""
        c = self.config
        v = self.saturate(command, c.max_linear_speed, c.max_angular_speed)
        if self._lag is not None:
            v = self.previous + self._lag * (v - self.previous)
        v = np.clip(v, self.previous - self._step, self.previous + self._step)
        self.previous = v
        if c.slip_std > 0:
            v = v * (1.0 + c.slip_std * slip_normals)
        return v


class SensorStage:
    """Delays the measurements of B robots of ``num_markers`` markers by ``latency_cycles``,
    scales the depths by each robot's depth error of the episode, and adds pixel and depth
    noise."""

    def __init__(self, config: DynamicsConfig, batch_size: int, num_markers: int) -> None:
        self.config = config
        self.num_markers = int(num_markers)
        self._queue: deque | None = None
        self.depth_scale = np.ones(batch_size)

    def state_spec(self) -> dict:
        """The entries of ``state_dict``: the delay line, oldest first, as ``queue_s``
        ``(B, latency, N, 2)``, ``queue_depth`` and ``queue_found`` ``(B, latency, N)``; and
        each robot's depth scale of the episode ``(B,)``."""
        B, L, N = len(self.depth_scale), int(self.config.latency_cycles), self.num_markers
        return {"queue_s": array(np.float64, B, L, N, 2), "queue_depth": array(np.float64, B, L, N),
                "queue_found": array(np.bool_, B, L, N), "depth_scale": array(np.float64, B)}

    def state_dict(self) -> dict:
        """The state after the first ``reset`` (before it there is no delay line)."""
        if self._queue is None:
            raise ValueError("a sensor stage has no state before its first reset")
        spec = self.state_spec()
        lines = {}
        for k, name in enumerate(("queue_s", "queue_depth", "queue_found")):
            line = np.empty(spec[name].shape, dtype=spec[name].dtype)
            for age, entry in enumerate(self._queue):
                line[:, age] = entry[k]
            lines[name] = line
        return {**lines, "depth_scale": self.depth_scale.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Go on from ``state``, a ``state_dict`` checked against ``state_spec``."""
        self._queue = deque(tuple(state[name][:, age].copy() for name in ("queue_s", "queue_depth", "queue_found"))
                            for age in range(int(self.config.latency_cycles)))
        self.depth_scale = state["depth_scale"].copy()

    def reset(self, robots: np.ndarray, s, depth, found, noise: CycleNoise, depth_scale=None):
        """Fill the delay line of ``robots`` with their first measurement (no older one
        exists) from the full-batch ``s, depth, found``, and give them their depth error of
        the episode, ``depth_scale`` ``(len(robots),)`` (default 1); return what those robots
        see now, ``(s[robots], depth[robots])`` with noise."""
        if self._queue is None:
            latency = int(self.config.latency_cycles)
            self._queue = deque((s.copy(), depth.copy(), found.copy()) for _ in range(latency))
        for qs, qd, qf in self._queue:
            qs[robots], qd[robots], qf[robots] = s[robots], depth[robots], found[robots]
        self.depth_scale[robots] = 1.0 if depth_scale is None else depth_scale
        return self._noisy(s[robots], depth[robots], noise, robots)

    def __call__(self, s, depth, found, noise: CycleNoise):
        """Push the newest measurement of every robot; return the one the controller sees
        now, ``(s, depth, found)`` with noise on ``s`` and ``depth``."""
        self._queue.append((s, depth, found))
        s, depth, found = self._queue.popleft()
        return (*self._noisy(s, depth, noise, slice(None)), found)

    def _noisy(self, s, depth, noise: CycleNoise, robots):
        c = self.config
        if c.depth_error > 0:
            depth = depth * self.depth_scale[robots][:, None]
        if c.pixel_noise_std > 0:
            s = s + c.pixel_noise_std * noise.pixel
        if c.depth_noise_std > 0:
            depth = depth + c.depth_noise_std * noise.depth
        return s, depth
