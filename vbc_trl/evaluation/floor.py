"""The time-optimal floor: the fewest cycles any controller could need from a start, under the
platform's speed and acceleration limits.

From rest, a platform whose speed is at most ``V`` and whose speed changes by at most ``A``
per cycle covers at most ``sum_k min(V, k A) dt`` in ``n`` cycles (``cycles_to_cover``). The
floor is the first ``n`` at which both its translation and its rotation could have reached the
goal's success region, plus the cycles the measurement lags (``latency_cycles``) and the cycles
the success test holds (``success_hold_cycles - 1``): success is judged on delayed images, and
needs the error below the threshold for that many measurements in a row. A start already
inside the region needs the hold alone (``success_hold_cycles - 1`` cycles, at least the one
cycle of an episode): the delay line starts full of the first image.

Why it bounds every controller: each limit is taken at its most generous. The planar base's
linear speed and acceleration are clipped per axis after the speed limit, so the speed is at
most ``sqrt(2) V`` and changes by at most ``sqrt(2) a dt`` per cycle; the free camera's speeds
and accelerations are limited per component, so the norms by ``sqrt(3)`` times the limits.
Translation adds up along any path and rotation angles add up, so neither can beat the
straight line at the limits. Slip can make the executed twist faster than commanded: the
limits are multiplied by ``1 + SLIP_SIGMAS`` slip standard deviations. An actuator lag only
slows the platform and is left out.

The success region is taken at its widest (``tolerances``): ``tolerance_t`` of translation and
``tolerance_r`` of rotation short of the goal count as arrived, each at its largest over the
region. For the planar base this is a bound: with ``x*_i`` the goal's normalised points and
``e_i`` the normalised errors of a pose that passes the test, ``e_i = (Q - I) x*_i + t / Z``
(``Q`` the yaw error, ``t`` the translation error), so every set of disjoint pairs ``(i, j)``
gives ``2 sin(|yaw|/2) sum |x*_i - x*_j| <= sum |e_i|`` and the mean gives ``|t| / Z <=
mean |e_i| + 2 sin(|yaw|/2) |mean x*_i|``. For the free camera it holds to first order in the
pose error: there the region is the ellipsoid ``|L q|^2 < eps^2`` of the stacked point
interaction matrix ``L`` at the goal, whose extents in translation and rotation are the square
roots of the largest eigenvalues of the blocks of ``eps^2 (L^T L)^-1``; a camera orbiting the
target keeps its image nearly still, so the region reaches far along the orbit.

The floor ignores what can only make a controller slower (visibility of the markers, the need
to stop in the region, the coupling of translation and rotation in one region) and measurement
noise, which can let a lucky draw pass the test early; ``docs/results.md`` says how loose it is.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.interaction import point_interaction_matrix
from ..control.law import normalised
from ..sim.se3 import homogeneous, thetau_from_rotation

SLIP_SIGMAS = 6.0


def cycles_to_cover(distance: float, speed: float, step: float, dt: float) -> int:
    """The fewest cycles from rest to cover ``distance`` with speed at most ``speed`` and
    speed changes of at most ``step`` per cycle (each cycle moves ``v_k dt``); either limit
    may be infinite."""
    if distance <= 0:
        return 0
    if not (speed > 0 and step > 0):
        raise ValueError(f"speed={speed!r} and step={step!r} never cover {distance!r}: both must be > 0")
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


def error_bounds(sim) -> tuple[float, float]:
    """Bounds on ``sum_i |e_i|`` and ``sum_i |e_i|^2`` of the normalised errors ``e_i`` of
    any features that pass the scenario's success test."""
    config, k = sim.config, sim.camera
    n = sim.scenario.num_markers
    if config.success_error == "norm2":  # sum |e_i|^2 < threshold; Cauchy-Schwarz for the sum
        return math.sqrt(n * config.success_threshold), config.success_threshold
    total = n * config.success_threshold / min(k.fx, k.fy)  # the mean pixel error times N
    return total, total**2


def _best_pairing(points: np.ndarray) -> float:
    """The largest sum of distances over sets of disjoint pairs of ``points`` ``(N, 2)``."""
    if len(points) < 2:
        return 0.0
    rest = points[1:]
    best = _best_pairing(rest)  # the first point left unpaired
    for k in range(len(rest)):
        pair = float(np.linalg.norm(points[0] - rest[k]))
        best = max(best, pair + _best_pairing(np.delete(rest, k, axis=0)))
    return best


def tolerances(sim) -> tuple[float, float]:
    """How far short of the goal (translation m, rotation rad) the success region may reach."""
    total, squares = error_bounds(sim)
    goal_points = normalised(sim.s_star, sim.camera)
    if sim.motion.twist_dim == 3:
        pairing = _best_pairing(goal_points)
        sin_half = min(1.0, total / (2.0 * pairing)) if pairing > 0 else 1.0
        centroid = float(np.linalg.norm(goal_points.mean(axis=0)))
        depth = float(np.max(sim.depth_star))
        lateral = depth * (total / len(goal_points) + 2.0 * sin_half * centroid)
        return lateral, 2.0 * math.asin(sin_half)
    L = point_interaction_matrix(goal_points, sim.depth_star)
    M = L.T @ L
    if np.linalg.matrix_rank(M) < M.shape[0]:  # some motion leaves the image still
        return math.inf, math.inf
    inverse = np.linalg.inv(M)
    extent = [math.sqrt(squares * float(np.linalg.eigvalsh(inverse[b, b]).max()))
              for b in (slice(0, 3), slice(3, 6))]
    return extent[0], extent[1]


def floor_cycles(sim, starts: np.ndarray) -> np.ndarray:
    """The floor of each start ``(E, P)`` in the simulator's scenario and dynamics."""
    c, dt = sim.config.dynamics, sim.config.control_period
    hold = sim.config.success_hold_cycles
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
        reach = max(n_t, n_r)
        out.append(reach + int(c.latency_cycles) + hold - 1 if reach else max(hold - 1, 1))
    return np.asarray(out, dtype=np.int64)
