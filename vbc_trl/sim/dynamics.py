"""What stands between the servo law and the robot: actuation limits, camera latency, sensor
noise and wheel slip, as one small vectorised stage shared by every motion backend.

Defaults follow a KUKA youBot omnidirectional base and a Kinect-class RGB-D camera; the
sources and the choices they left open are listed in ``docs/dynamics.md``. The stages draw no
random numbers themselves: each cycle hands them standard normals (``CycleNoise``) from the
robots' own streams (``vbc_trl.sim.streams``), so their output is a function of their input.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from ..options import dynamics_switch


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

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if np.isnan(value) or value < 0:
                raise ValueError(
                    f"dynamics.{f.name}={value!r} is not allowed: must be >= 0 (inf for no limit)"
                )
        if int(self.latency_cycles) != self.latency_cycles:
            raise ValueError(
                f"dynamics.latency_cycles={self.latency_cycles!r} is not allowed: must be an integer"
            )

    @classmethod
    def ideal(cls) -> DynamicsConfig:
        """No limits, latency, noise or slip: the textbook kinematic loop."""
        inf = float("inf")
        return cls(inf, inf, inf, inf, 0, 0.0, 0.0, 0.0, 0.0)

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
    """The standard normals of one control cycle for k robots of N markers: ``slip (k, 3)``,
    ``extractor (k, N, 2)`` (analytic features only), ``pixel (k, N, 2)``, ``depth (k, N)``."""

    slip: np.ndarray
    extractor: np.ndarray
    pixel: np.ndarray
    depth: np.ndarray

    @staticmethod
    def width(num_markers: int) -> int:
        """Normals per robot and cycle."""
        return 3 + 5 * int(num_markers)

    @classmethod
    def from_rows(cls, rows: np.ndarray, num_markers: int) -> CycleNoise:
        """Split rows ``(k, width)`` of a noise stream into the cycle's draws."""
        k, n = rows.shape[0], int(num_markers)
        return cls(
            slip=rows[:, :3],
            extractor=rows[:, 3 : 3 + 2 * n].reshape(k, n, 2),
            pixel=rows[:, 3 + 2 * n : 3 + 4 * n].reshape(k, n, 2),
            depth=rows[:, 3 + 4 * n :],
        )


class ActuationStage:
    """Turns commanded body twists ``(B, 3)`` into executed ones: saturation, acceleration
    limits against the last executed twist, then multiplicative wheel slip."""

    def __init__(self, config: DynamicsConfig, batch_size: int, dt: float) -> None:
        self.config = config
        self.dt = float(dt)
        self.previous = np.zeros((batch_size, 3))
        c = config
        self._speed = np.array([c.max_linear_speed, c.max_linear_speed, c.max_angular_speed])
        self._accel = np.array([c.max_linear_accel, c.max_linear_accel, c.max_angular_accel])

    def reset(self, mask: np.ndarray) -> None:
        self.previous[mask] = 0.0

    def __call__(self, command: np.ndarray, slip_normals: np.ndarray) -> np.ndarray:
        """Executed twists for ``command`` ``(B, 3)``; ``slip_normals`` ``(B, 3)``."""
        v = np.asarray(command, dtype=np.float64).copy()
        # Linear saturation scales (vx, vy) together so the direction is kept.
        speed = np.hypot(v[:, 0], v[:, 1])
        scale = np.minimum(1.0, self._speed[0] / np.maximum(speed, 1e-300))
        v[:, :2] *= scale[:, None]
        v[:, 2] = np.clip(v[:, 2], -self._speed[2], self._speed[2])
        step = self._accel * self.dt
        v = np.clip(v, self.previous - step, self.previous + step)
        self.previous = v
        if self.config.slip_std > 0:
            v = v * (1.0 + self.config.slip_std * slip_normals)
        return v


class SensorStage:
    """Delays measurements by ``latency_cycles`` and adds pixel and depth noise."""

    def __init__(self, config: DynamicsConfig) -> None:
        self.config = config
        self._queue: deque | None = None

    def reset(self, robots: np.ndarray, s, depth, found, noise: CycleNoise):
        """Fill the delay line of ``robots`` with their first measurement (no older one
        exists) from the full-batch ``s, depth, found``; return what those robots see now,
        ``(s[robots], depth[robots])`` with noise."""
        if self._queue is None:
            latency = int(self.config.latency_cycles)
            self._queue = deque((s.copy(), depth.copy(), found.copy()) for _ in range(latency))
        for qs, qd, qf in self._queue:
            qs[robots], qd[robots], qf[robots] = s[robots], depth[robots], found[robots]
        return self._noisy(s[robots], depth[robots], noise)

    def __call__(self, s, depth, found, noise: CycleNoise):
        """Push the newest measurement of every robot; return the one the controller sees
        now, ``(s, depth, found)`` with noise on ``s`` and ``depth``."""
        self._queue.append((s, depth, found))
        s, depth, found = self._queue.popleft()
        return (*self._noisy(s, depth, noise), found)

    def _noisy(self, s, depth, noise: CycleNoise):
        c = self.config
        if c.pixel_noise_std > 0:
            s = s + c.pixel_noise_std * noise.pixel
        if c.depth_noise_std > 0:
            depth = depth + c.depth_noise_std * noise.depth
        return s, depth
