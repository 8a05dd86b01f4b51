"""The time-optimal floor: its value on hand-computed starts (the ramp of a bang-bang profile
worked out in closed form: a triangle while the acceleration limit binds, then a trapezoid at
the speed limit), for the planar base and the free camera; never above a bang-bang law with
perfect knowledge simulated through the simulator's own dynamics; its tolerances enclosing the
success region; and never above the cycles of any controller or of the oracle."""

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation.floor import _pose_change, cycles_to_cover, floor_cycles, tolerances
from vbc_trl.evaluation.oracle import oracle_search
from vbc_trl.sim.se3 import homogeneous, pose_vector, thetau_from_rotation
from vbc_trl.sim.simulator import make_sim

#: A planar scenario whose goal lies under the centre of the target, yaw 0: the goal's four
#: normalised points are (+-0.075, +-0.075) (0.15 m at a depth of 2.25 - 0.25 = 2.0 m).
CENTRED = """name: centred
goal: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}
start: {x_m: [-0.4, 0.4], y_m: [-0.4, 0.4], yaw_deg: [-90.0, 90.0]}
target: {centre_xy_m: [0.0, 0.0], side_m: 0.30, marker_radius_m: 0.05, ceiling_height_m: 2.25}
"""
#: No noise and no slip: the limits alone, the slip boost 1.
QUIET = {"pixel_noise_std": 0.0, "depth_noise_std": 0.0, "slip_std": 0.0, "extractor_noise_px": 0.0,
         "lag_s": 0.0, "depth_error": 0.0}
F = 120.0 / math.tan(math.radians(22.5))  # px, fx = fy at 320x240 (docs/geometry.md)
Z = 2.0
#: The planar tolerances by hand, mean_px test of 2 px over 4 markers: sum |e_i| < 8 px = 8 / F
#: normalised; the centroid is on the axis, so the translation is 2 px of the mean error at
#: Z; the best pairing is the two diagonals, 2 * 0.15 sqrt(2), so 2 sin(yaw / 2) < (8 / F) / 0.3 sqrt(2).
TOL_T = Z * 2.0 / F
TOL_R = 2.0 * math.asin((8.0 / F) / (2.0 * 2.0 * 0.15 * math.sqrt(2.0)))


@pytest.fixture(scope="module")
def centred(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "centred.yaml"
    path.write_text(CENTRED)
    return str(path)


def _ramp(distance: float, speed: float, step: float, dt: float) -> int:
    """The cycles of the ramp in closed form: ``v_k = min(speed, k step)``; while ``k step``
    stays under the speed (the triangle), ``k`` cycles cover ``step dt k (k + 1) / 2``; after
    ``m = floor(speed / step)`` cycles the rest goes at ``speed`` (the trapezoid)."""
    if distance <= 0:
        return 0
    if math.isinf(step):
        return math.ceil(distance / (speed * dt))
    m = math.floor(speed / step)
    triangle = step * dt * m * (m + 1) / 2
    if distance <= triangle:
        return math.ceil((math.sqrt(1.0 + 8.0 * distance / (step * dt)) - 1.0) / 2.0)
    return m + math.ceil((distance - triangle) / (speed * dt))


def test_cycles_to_cover_matches_the_ramp_in_closed_form():
    # no acceleration limit: D / (V dt) cycles at full speed
    assert cycles_to_cover(1.0, 0.5, math.inf, 0.1) == math.ceil(1.0 / 0.05)
    assert cycles_to_cover(1.0, 0.5, 1e9, 0.1) == math.ceil(1.0 / 0.05)
    # a pure ramp: k cycles cover step dt k (k + 1) / 2
    k = 7
    assert cycles_to_cover(0.01 * 0.1 * k * (k + 1) / 2, 1e9, 0.01, 0.1) == k
    assert cycles_to_cover(0.0, 1.0, 1.0, 0.1) == 0
    assert cycles_to_cover(1.0, math.inf, math.inf, 0.1) == 1
    for distance in (0.03, 0.3, 0.61, 1.7, 4.2):
        assert cycles_to_cover(distance, 0.8, 0.13, 0.1) == _ramp(distance, 0.8, 0.13, 0.1), distance
    with pytest.raises(ValueError, match="never cover"):
        cycles_to_cover(1.0, 0.0, 1.0, 0.1)


def test_the_planar_tolerances_by_hand(centred):
    tol_t, tol_r = tolerances(make_sim(centred, "analytic"))
    assert tol_t == pytest.approx(TOL_T, rel=1e-6)
    assert tol_r == pytest.approx(TOL_R, rel=1e-6)


ROOT2 = math.sqrt(2.0)
PLANAR_CASES = {
    # no acceleration limit: the translation at sqrt(2) 0.8 m/s, 1.3 m less the tolerance
    "translation-limited": ({"max_linear_accel": math.inf, "max_angular_accel": math.inf, "latency_cycles": 0},
                            1, (1.2, -0.5, 0.03), _ramp(1.3 - TOL_T, ROOT2 * 0.8, math.inf, 0.1)),
    # 2 rad at 1 rad/s; the translation is inside the tolerance
    "rotation-limited": ({"max_linear_accel": math.inf, "max_angular_accel": math.inf, "latency_cycles": 0},
                         1, (0.01, 0.0, 2.0), _ramp(2.0 - TOL_R, 1.0, math.inf, 0.1)),
    # the translation-limited start with 3 cycles of latency and a hold of 5: 3 + 4 more
    "latency": ({"max_linear_accel": math.inf, "max_angular_accel": math.inf, "latency_cycles": 3},
                5, (1.2, -0.5, 0.03), _ramp(1.3 - TOL_T, ROOT2 * 0.8, math.inf, 0.1) + 3 + 4),
    # 0.36 m at 1 m/s^2 per axis: inside the triangle (8 cycles of ramp cover 0.51 m)
    "acceleration, triangle": ({"max_linear_accel": 1.0, "max_angular_accel": 2.0, "latency_cycles": 0},
                               1, (0.3, 0.2, 0.0), _ramp(math.hypot(0.3, 0.2) - TOL_T, ROOT2 * 0.8, ROOT2 * 0.1, 0.1)),
    # 0.8 rad at 2 rad/s^2: 5 cycles of ramp cover 0.3 rad, the rest at 1 rad/s
    "acceleration, trapezoid": ({"max_linear_accel": 1.0, "max_angular_accel": 2.0, "latency_cycles": 0},
                                1, (0.0, 0.0, 0.8), _ramp(0.8 - TOL_R, 1.0, 0.2, 0.1)),
    # slip of 5 % per axis: every limit 1 + 6 * 0.05 = 1.3 times larger
    "slip": ({"max_linear_accel": 1.0, "max_angular_accel": 2.0, "latency_cycles": 1, "slip_std": 0.05},
             5, (-0.9, 0.7, 0.1), _ramp(math.hypot(0.9, 0.7) - TOL_T, 1.3 * ROOT2 * 0.8, 1.3 * ROOT2 * 0.1, 0.1) + 1 + 4),
}


@pytest.mark.parametrize("case", PLANAR_CASES)
def test_the_planar_floor_by_hand(centred, case):
    dynamics, hold, start, expected = PLANAR_CASES[case]
    sim = make_sim(centred, "analytic", dynamics={**QUIET, **dynamics}, success_hold_cycles=hold)
    assert floor_cycles(sim, np.array([start])).tolist() == [expected]


def test_the_hand_cases_are_the_cases_they_say():
    """Each case's binding limit is the one its name gives, and the floors are not all alike."""
    expected = {name: case[3] for name, case in PLANAR_CASES.items()}
    assert expected["translation-limited"] == 12  # 1.2862 m / 0.11314 m per cycle
    assert expected["rotation-limited"] == 20  # 1.9349 rad / 0.1 rad per cycle
    assert expected["latency"] == 19  # 12 + 3 + 4
    assert expected["acceleration, triangle"] == 7  # k (k + 1) / 2 >= 0.3467 / 0.014142
    assert expected["acceleration, trapezoid"] == 10  # 5 + ceil(0.4349 / 0.1)
    assert expected["slip"] == 17  # 8 + ceil((1.1264 - 0.6619) / 0.14708), + 1 + 4


def test_a_start_in_the_success_region_needs_the_hold_alone(centred):
    sim = make_sim(centred, "analytic", dynamics={**QUIET, "latency_cycles": 2}, success_hold_cycles=5)
    assert floor_cycles(sim, np.array([[0.001, 0.0, 0.01]])).tolist() == [4]
    sim = make_sim(centred, "analytic", dynamics={**QUIET, "latency_cycles": 2}, success_hold_cycles=1)
    assert floor_cycles(sim, np.array([[0.001, 0.0, 0.01]])).tolist() == [1]  # an episode has a cycle


def _camera_tolerances(sim) -> tuple[float, float]:
    """The free camera's tolerances a second way: ViSP's point matrix at the goal written
    out, and the largest translation (rotation) on the ellipsoid ``|L q|^2 <= eps^2`` from the
    Schur complement of the other block, ``eps / sqrt(min eig(M_tt - M_tr M_rr^-1 M_rt))``."""
    rows = []
    for (x, y), z in zip(sim.s_star / [sim.camera.fx, sim.camera.fy] - [sim.camera.cx / sim.camera.fx,
                                                                          sim.camera.cy / sim.camera.fy],
                         sim.depth_star, strict=True):
        rows += [[-1 / z, 0, x / z, x * y, -(1 + x * x), y], [0, -1 / z, y / z, 1 + y * y, -x * y, -x]]
    M = np.array(rows).T @ np.array(rows)
    out = []
    for keep, drop in ((slice(0, 3), slice(3, 6)), (slice(3, 6), slice(0, 3))):
        schur = M[keep, keep] - M[keep, drop] @ np.linalg.solve(M[drop, drop], M[drop, keep])
        out.append(math.sqrt(sim.config.success_threshold / np.linalg.eigvalsh(schur).min()))
    return out[0], out[1]


def _moved(goal: np.ndarray, translation=(0.0, 0.0, 0.0), thetau=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The goal pose moved by ``translation`` (world frame) and turned by ``thetau`` (camera frame)."""
    M = homogeneous(goal) @ homogeneous(np.concatenate([[0.0, 0.0, 0.0], thetau]))
    M[:3, 3] += translation
    return pose_vector(M)


ROOT3 = math.sqrt(3.0)
CAMERA_DT = 0.04
W_CAM = math.pi / 2  # visp_random's 90 deg/s


@pytest.mark.parametrize("case", ["translation-limited", "rotation-limited", "latency", "acceleration"])
def test_the_free_camera_floor_by_hand(case):
    dynamics = {**QUIET, "max_linear_speed": 1.0, "max_angular_speed": W_CAM, "max_linear_accel": math.inf,
                "max_angular_accel": math.inf, "latency_cycles": 0}
    if case == "latency":
        dynamics["latency_cycles"] = 4
    if case == "acceleration":  # visp_random's own limits: 1 m/s^2 and 180 deg/s^2
        dynamics.update(max_linear_accel=1.0, max_angular_accel=math.pi)
    sim = make_sim("visp_random", "analytic", dynamics=dynamics)
    tol_t, tol_r = _camera_tolerances(sim)
    assert tolerances(sim) == pytest.approx((tol_t, tol_r), rel=1e-9)
    goal = sim.scenario.goal
    if case == "rotation-limited":  # 1.2 rad about (2, -1, 2) / 3, every component's limit sqrt(3) times
        start = _moved(goal, thetau=1.2 * np.array([2.0, -1.0, 2.0]) / 3.0)
        expected = _ramp(1.2 - tol_r, ROOT3 * W_CAM, math.inf, CAMERA_DT)
    else:  # 0.9 m along (3, 4, 0) / 5 at sqrt(3) m/s
        start = _moved(goal, translation=0.9 * np.array([0.6, 0.8, 0.0]))
        step = ROOT3 * 1.0 * CAMERA_DT if case == "acceleration" else math.inf
        expected = _ramp(0.9 - tol_t, ROOT3 * 1.0, step, CAMERA_DT) + (4 if case == "latency" else 0)
    assert floor_cycles(sim, start[None]).tolist() == [expected]
    # 0.6853 m / 0.06928 m per cycle; 0.9188 rad / 0.1088 rad per cycle; 10 + 4; a triangle:
    # 25 cycles of ramp would cover 0.9007 m, and k (k + 1) / 2 >= 0.6853 / 0.0027713 at k = 22
    hand = {"translation-limited": 10, "rotation-limited": 9, "latency": 14, "acceleration": 22}
    assert expected == hand[case]


# -- an upper bound a second way: a bang-bang law that knows the pose ---------------------


def _braking(remaining: float, step: float, dt: float) -> float:
    """The fastest speed from which steps of ``step`` down to rest cover at most ``remaining``
    (at least one step, which the last cycle may take from rest)."""
    if math.isinf(step):
        return math.inf
    return step * max(1, math.floor((math.sqrt(1.0 + 8.0 * remaining / (step * dt)) - 1.0) / 2.0))


def _towards(error: np.ndarray, speed: float, step: float, dt: float) -> np.ndarray:
    """Bang-bang along ``error``: full speed, braking in time, no overshoot in one cycle."""
    distance = float(np.linalg.norm(error))
    if distance == 0.0:
        return np.zeros_like(error)
    return error / distance * min(speed, _braking(distance, step, dt), distance / dt)


def _bang_bang_cycles(sim, start: np.ndarray) -> int:
    """The cycles until the simulator reports success under a bang-bang law on the true pose
    (without noise or slip, the same commands as planned open loop from the start)."""
    c, dt = sim.config.dynamics, sim.config.control_period
    goal = sim.scenario.goal
    sim.reset(starts=start[None])
    for cycle in range(1, sim.config.max_steps + 1):
        pose = sim.pose[0]
        if len(goal) == 3:
            turn = np.array([[math.cos(pose[2]), math.sin(pose[2])], [-math.sin(pose[2]), math.cos(pose[2])]])
            move, rotate = turn @ (goal[:2] - pose[:2]), np.array([(goal[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi])
        else:
            a, b = homogeneous(pose), homogeneous(goal)
            move, rotate = a[:3, :3].T @ (b[:3, 3] - a[:3, 3]), thetau_from_rotation(a[:3, :3].T @ b[:3, :3])
        command = np.concatenate([_towards(move, c.max_linear_speed, c.max_linear_accel * dt, dt),
                                  _towards(rotate, c.max_angular_speed, c.max_angular_accel * dt, dt)])
        m = sim.step(command[None])
        assert not m.lost[0], f"the bang-bang law lost the target from {start}"
        if m.success[0]:
            return cycle
    raise AssertionError(f"the bang-bang law did not converge from {start}")


limits = st.fixed_dictionaries({
    "latency_cycles": st.integers(0, 3),
    "max_linear_accel": st.sampled_from([0.5, 1.0, 3.0, math.inf]),
    "max_angular_accel": st.sampled_from([1.0, 2.0, math.inf]),
})


@given(x=st.floats(-0.4, 0.4), y=st.floats(-0.4, 0.4), yaw=st.floats(-1.5, 1.5), hold=st.integers(1, 5), dynamics=limits)
def test_the_planar_floor_is_below_a_bang_bang_law(centred, x, y, yaw, hold, dynamics):
    sim = make_sim(centred, "analytic", dynamics={**QUIET, **dynamics}, success_hold_cycles=hold)
    start = np.array([x, y, yaw])
    assert floor_cycles(sim, start[None])[0] <= _bang_bang_cycles(sim, start)


offsets = st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3)
turns = st.lists(st.floats(-0.12, 0.12), min_size=3, max_size=3)


@given(translation=offsets, thetau=turns, dynamics=limits)
def test_the_free_camera_floor_is_below_a_bang_bang_law(translation, thetau, dynamics):
    sim = make_sim("visp_random", "analytic", dynamics={**QUIET, **dynamics})
    start = _moved(sim.scenario.goal, translation, thetau)
    assert floor_cycles(sim, start[None])[0] <= _bang_bang_cycles(sim, start)


# -- the tolerances enclose the success region ----------------------------------------------


def _region_edge(sim, direction: np.ndarray) -> np.ndarray:
    """The pose farthest along ``direction`` (a pose offset from the goal: planar ``(x, y,
    yaw)``, free camera a twist in the goal's frame) whose true features pass the success test."""
    goal = sim.scenario.goal

    def pose(scale):
        if len(goal) == 3:
            return goal + scale * direction
        return pose_vector(homogeneous(goal) @ homogeneous(scale * direction))

    def passes(scale):
        features = sim.projector.project(sim.motion.points_at(pose(scale)[None]))
        return bool(sim.success_error(features.s)[0] < sim.config.success_threshold)

    low, high = 0.0, 1.0
    while passes(high):
        low, high = high, 2.0 * high
    for _ in range(50):
        middle = (low + high) / 2.0
        low, high = (middle, high) if passes(middle) else (low, middle)
    return pose(low)


def _within_tolerances(sim, direction):
    tol_t, tol_r = tolerances(sim)
    translation, rotation = _pose_change(sim, _region_edge(sim, direction))
    assert translation <= tol_t * (1 + 1e-9), (translation, tol_t)
    assert rotation <= tol_r * (1 + 1e-9), (rotation, tol_r)


directions3 = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)
directions6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).filter(lambda v: np.linalg.norm(v) > 0.1)


@given(direction=directions3)
@example(direction=[0.0, 0.0, 1.0])  # a turn on the spot
@example(direction=[1.0, 0.0, 0.0])
def test_the_planar_success_region_lies_within_the_tolerances(centred, direction):
    _within_tolerances(make_sim(centred, "analytic"), 0.01 * np.asarray(direction))


@given(direction=directions6)
@example(direction=[0.75, 0.0, 0.0, 0.0, -1.0, 0.0])  # an orbit about the target: the image barely moves
@example(direction=[0.0, 0.75, 0.0, 1.0, 0.0, 0.0])
def test_the_free_camera_success_region_lies_within_the_tolerances(direction):
    _within_tolerances(make_sim("visp_random", "analytic"), 0.01 * np.asarray(direction))


# -- and below every controller -------------------------------------------------------------


@pytest.mark.parametrize(("scenario", "names"), [
    ("paper", ["a-jm@2", "d-jm@adaptive:3.9:1.4:11"]),
    ("hard", ["d-jm@1.3", "d-jm@adaptive:2.7:1.2:60", "c-jm@3"]),
    ("visp_random", ["a-jm@3", "a-jm@adaptive:5.2:2.7:42", "c-jm@adaptive:4:0.4:30"]),
])
def test_the_floor_is_below_every_controller(scenario, names):
    episodes = 20
    floor = None
    for name in names:
        loop = make_loop(scenario, "analytic", 3, batch_size=episodes)
        records = rollout(loop, controller_from_name(name))
        if floor is None:
            floor = floor_cycles(loop.sim, np.stack([r.start_pose for r in records]))
        cycles = np.array([r.cycles for r in records if r.success])
        assert len(cycles), name
        assert np.all(cycles >= floor[[r.success for r in records]]), name
    oracle = oracle_search(scenario=scenario, seed=3, episodes=episodes, oracle_episodes=2, cache_dir=None,
                           space="mix_gain", beam=1, segments=4)
    for row in oracle["episodes"]:
        assert row["cycles"] >= floor[row["episode"]]
    assert floor.min() >= 1
