"""The time-optimal floor: the fewest cycles any controller could need from a start, under the
platform's speed and acceleration limits.

From rest, a platform whose speed is at most ``V`` and whose speed changes by at most ``A``
per cycle covers at most ``sum_k min(V, k A) dt`` in ``n`` cycles. The floor is the first
``n`` at which both its translation and its rotation could have reached the goal's success
region, plus the cycles the measurement lags (``latency_cycles``) and the cycles the success
test holds (``success_hold_cycles - 1``): success is judged on delayed images, and needs the
error below the threshold for that many measurements in a row.

Why it bounds every controller: each limit is taken at its most generous. The planar base's
linear acceleration is clipped per axis, so the speed changes by at most ``sqrt(2) a dt`` per
cycle; the free camera's speeds and accelerations are limited per component, so the norms by
``sqrt(3)`` times the limits. Slip can make the executed twist faster than commanded: the
limits are multiplied by ``1 + SLIP_SIGMAS`` slip standard deviations. The success region is
taken wide: a translation ``tolerance_t`` and a rotation ``tolerance_r`` short of the goal
count as arrived, with ``tolerance_t = N * threshold * Z / f`` (every marker off by N times
the mean threshold) for a planar base, ``sqrt(threshold) * Z / r`` for ViSP's ``||e||^2`` test
(``r`` the smallest normalised radius of a desired point: a move along the optical axis
shifts the points by ``r`` times it), and ``tolerance_r`` the same image distance over the
smallest radius of a marker around the image centre. The tests check the floor against every controller and the oracle.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.se3 import homogeneous, thetau_from_rotation

SLIP_SIGMAS = 6.0


def cycles_to_cover(distance: float, speed: float, step: float, dt: float) -> int:
    """The fewest cycles from rest to cover ``distance`` with speed at most ``speed`` and
    speed changes of at most ``step`` per cycle (each cycle moves ``v_k dt``)."""
    if distance <= 0:
        return 0
    if not (math.isfinite(speed) and math.isfinite(step)):
        return 1
    covered, v, n = 0.0, 0.0, 0
    while covered < distance:
        n += 1
        v = min(speed, v + step)
        covered += v * dt
    return n


def _pose_change(sim, start: np.ndarray) -> tuple[float, float]:
    """The translation (m) and rotation (rad) from ``start`` to the scenario's goal."""
    goal = sim.scenario.goal
    if len(goal) == 3:
        turn = (goal[2] - start[2] + math.pi) % (2 * math.pi) - math.pi
        return float(np.hypot(*(goal[:2] - start[:2]))), abs(turn)
    a, b = homogeneous(start), homogeneous(goal)
    rotation = np.linalg.norm(thetau_from_rotation(a[:3, :3].T @ b[:3, :3]))
    return float(np.linalg.norm(b[:3, 3] - a[:3, 3])), float(rotation)


def tolerances(sim) -> tuple[float, float]:
    """How far short of the goal (translation m, rotation rad) the success region may reach."""
    config, k = sim.config, sim.camera
    centred = sim.s_star - np.array([k.cx, k.cy])
    radius_px = max(float(np.linalg.norm(centred, axis=-1).min()), 1.0)
    depth = float(np.min(sim.depth_star))
    n = sim.scenario.num_markers
    if config.success_error == "norm2":
        image_px = math.sqrt(config.success_threshold) * k.fx
    else:
        image_px = n * config.success_threshold
    lateral = image_px * depth / k.fx
    if sim.motion.twist_dim == 6:  # a move along the optical axis shifts points radially only
        lateral /= min(1.0, radius_px / k.fx)
    return lateral, image_px / radius_px


def floor_cycles(sim, starts: np.ndarray) -> np.ndarray:
    """The floor of each start ``(E, P)`` in the simulator's scenario and dynamics."""
    c, dt = sim.config.dynamics, sim.config.control_period
    boost = 1.0 + SLIP_SIGMAS * c.slip_std
    axes = 2 if sim.motion.twist_dim == 3 else 3  # components of each kind in a twist
    root = math.sqrt(axes)
    rot_root = 1.0 if axes == 2 else root
    tol_t, tol_r = tolerances(sim)
    out = []
    for start in np.asarray(starts, dtype=np.float64):
        distance, rotation = _pose_change(sim, start)
        n_t = cycles_to_cover(distance - tol_t, root * c.max_linear_speed * boost,
                              root * c.max_linear_accel * dt * boost, dt)
        n_r = cycles_to_cover(rotation - tol_r, rot_root * c.max_angular_speed * boost,
                              rot_root * c.max_angular_accel * dt * boost, dt)
        out.append(max(n_t, n_r, 1) + int(c.latency_cycles) + sim.config.success_hold_cycles - 1)
    return np.asarray(out, dtype=np.int64)
