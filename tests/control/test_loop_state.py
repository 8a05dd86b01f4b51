"""A loop's state (``ServoLoop.state_dict``) is arrays with the robot as their leading axis
and JSON scalars, from which a loop of the same options goes on bit-identically; the state of
some robots cut out of a batch's (``select_robots``) goes on in a loop of those robots alone
as in the batch, and states joined into a batch's rows (``merge_robots``) go on there as
alone; a state that does not fit the live loop is refused by name, and leaves it as it was."""

import json

import numpy as np
import pytest

from vbc_trl.control.gains import AdaptiveGain
from vbc_trl.control.loop import make_loop
from vbc_trl.sim.state import merge_robots, select_robots

CASES = {
    "paper": {},
    "hard": {"scenario": "hard"},  # actuator lag and a depth error per episode
    "preference": {"w_fluctuation_max": 2.0, "observation": "preference"},  # weights, previous twists
    "ideal": {"dynamics": "off"},  # no latency: an empty delay line
    "latency": {"dynamics": {"latency_cycles": 3}},
    "free_camera": {"scenario": "visp_random"},
    "fixed_start": {"scenario": "visp_tutorial"},
}
GAIN = AdaptiveGain(2.0, 0.3, 5.0)


def _loop(case: str, batch_size: int, seed: int = 0):
    return make_loop(features="analytic", seed=seed, batch_size=batch_size, max_steps=25, **CASES[case])


def _drive(loop, mixes: np.ndarray) -> list[dict]:
    """Step ``loop`` once per row of ``mixes`` ``(T, B)`` (an adaptive gain with continuous
    sequencing), then reset the robots that are done (none, often); what every step gave,
    and the reset robots' observations (NaN in the other rows)."""
    trace = []
    for mix in mixes:
        c = loop.step(mix, gain=GAIN, mu=4.0)
        m = c.measurement
        trace.append({"observation": c.observation, "reward": c.reward, "gain": c.gain, "s": m.s, "depth": m.depth,
                      "pose": m.pose, "twist": m.twist, "cycle": m.cycle, "done": c.done})
        done = c.done
        reset = loop.reset(done)
        trace.append({"reset": np.where(done[:, None], reset.observation, np.nan)})
    return [{k: v.copy() for k, v in cycle.items()} for cycle in trace]


def _assert_same(trace: list[dict], rows_trace: list[dict], rows=slice(None)) -> None:
    assert len(trace) == len(rows_trace)
    for t, (whole, part) in enumerate(zip(trace, rows_trace, strict=True)):
        for name in whole:
            np.testing.assert_array_equal(whole[name][rows], part[name], err_msg=f"{name} of record {t}")


def _assert_states_equal(state: dict, other: dict) -> None:
    assert state.keys() == other.keys()
    for name, value in state.items():
        if isinstance(value, np.ndarray):
            assert value.dtype == other[name].dtype, name
            np.testing.assert_array_equal(value, other[name], err_msg=name)
        else:
            assert value == other[name], name


def _mixes(cycles: int, robots: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).random((cycles, robots))


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_loaded_loop_goes_on_bit_identical(case):
    """Through episodes' ends: 60 cycles of 25-cycle episodes, the state taken, and 90 more."""
    loop = _loop(case, 3, seed=5)
    loop.reset()
    _drive(loop, _mixes(60, 3))
    state = loop.state_dict()
    other = _loop(case, 3, seed=77)  # another seed, never reset: the state sets it all
    other.load_state_dict(state)
    _assert_states_equal(other.state_dict(), state)
    later = _mixes(90, 3, seed=2)
    _assert_same(_drive(loop, later), _drive(other, later))
    _assert_states_equal(other.state_dict(), loop.state_dict())


@pytest.mark.parametrize("case", ["paper", "preference", "free_camera"])
def test_the_state_is_arrays_per_robot_and_json_scalars(case):
    loop = _loop(case, 3)
    loop.reset()
    loop.step(0.5)
    state = loop.state_dict()
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    scalars = {k: v for k, v in state.items() if k not in arrays}
    assert {v.shape[0] for v in arrays.values()} == {3}
    assert {v.dtype for v in arrays.values()} <= {np.dtype(np.float64), np.dtype(np.int64), np.dtype(np.bool_)}
    assert set(scalars) == {"sim.fixed_start_seen"}
    assert json.loads(json.dumps(scalars)) == scalars
    assert set(state) == set(loop.state_spec())


def test_no_state_before_the_first_reset():
    with pytest.raises(ValueError, match="no state before its first reset"):
        _loop("paper", 2).state_dict()


def test_a_loop_with_pybullet_scenes_has_no_state():
    pytest.importorskip("pybullet")
    loop = make_loop("paper", "analytic", 0, batch_size=1, motion="pybullet")
    try:
        loop.reset()
        with pytest.raises(ValueError, match="PyBullet scenes, whose state is not data"):
            loop.state_dict()
        other = _loop("paper", 1)
        other.reset()
        with pytest.raises(ValueError, match="PyBullet scenes"):
            loop.load_state_dict(other.state_dict())
    finally:
        loop.close()


def _stepped(case: str = "paper", batch_size: int = 3):
    loop = _loop(case, batch_size)
    loop.reset()
    _drive(loop, _mixes(30, batch_size))
    return loop, loop.state_dict()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda s: s.update({"sim.extra": np.zeros(3)}), "loop state entry 'sim.extra' is not allowed"),
    (lambda s: s.pop("sim.streams.rows"), "loop state entry 'sim.streams.rows' is missing"),
    (lambda s: s.update({"sim.pose": s["sim.pose"].astype(np.float32)}),
     "loop state entry 'sim.pose' is a float32 array of shape \\(3, 3\\): must be a float64 array"),
    (lambda s: s.update({"sim.cycle": s["sim.cycle"].astype(np.float64)}),
     "loop state entry 'sim.cycle' is a float64 array"),
    (lambda s: s.update({"sim.hold": np.array([0.0, np.nan, 1.0])}), "loop state entry 'sim.hold' is a float64"),
    (lambda s: s.update({"sim.streams.rows": np.zeros((3, 64, 24))}),
     "loop state entry 'sim.streams.rows' is a float64 array of shape \\(3, 64, 24\\)"),
    (lambda s: s.update({"sim.streams.rows": np.zeros((1, 2**20, 1))}),
     "loop state entry 'sim.streams.rows' is a float64 array of shape \\(1, 1048576, 1\\)"),
    (lambda s: s.update({"sim.streams.next_row": np.array([0, 65, 1])}),
     "loop state entry 'sim.streams.next_row' holds a value above 64"),
    (lambda s: s.update({"sim.cycle": np.array([0, -3, 1])}), "loop state entry 'sim.cycle' holds a value below 0"),
    (lambda s: s["sim.streams.generators"].__setitem__((0, 0, 4), 2),
     "loop state entry 'sim.streams.generators' holds a value above"),
    (lambda s: s.update({"sim.fixed_start_seen": 1}), "loop state entry 'sim.fixed_start_seen' is an int"),
    (lambda s: s.update({"sim.fixed_start_seen": float("nan")}),
     "loop state entry 'sim.fixed_start_seen' is a float"),
    (lambda s: s.update({"sim.pose": s["sim.pose"].tolist()}), "loop state entry 'sim.pose' is a list"),
    (lambda s: s["cycle.stepped"].__setitem__(0, True), "'cycle.stepped' mixes steps and resets"),
])
def test_a_state_off_the_live_loop_is_refused_by_name_and_changes_nothing(edit, message):
    _, crafted = _stepped()
    edit(crafted)
    other, _ = _stepped()
    other.step(0.2)
    before = other.state_dict()
    with pytest.raises(ValueError, match=message):
        other.load_state_dict(crafted)
    _assert_states_equal(other.state_dict(), before)


def test_a_state_of_other_options_or_robots_is_refused():
    _, state = _stepped("paper", 3)
    with pytest.raises(ValueError, match="'e1_initial' is a float64 array of shape \\(3, 3\\): must be a float64 "
                                         "array of shape \\(2, 3\\)"):
        _loop("paper", 2).load_state_dict(state)
    with pytest.raises(ValueError, match="'cycle.observation' is a float64 array of shape \\(3, 4\\)"):
        _loop("preference", 3).load_state_dict(state)
    with pytest.raises(ValueError, match="'sim.motion.pose' is not allowed"):  # a free camera keeps wMc
        _loop("free_camera", 3).load_state_dict(state)


SEEDS = np.array([11, 5, 40, 7, 23, 2])
B = 3


def _seeded(case: str, seeds: np.ndarray):
    loop = _loop(case, len(seeds))
    loop.sim.seed_robots(seeds)
    loop.reset()
    return loop


@pytest.mark.parametrize("case", ["hard", "preference", "free_camera"])
def test_each_seeds_rows_go_on_alone_as_in_the_batch(case):
    """A loop of 2B robots seeded per robot, stepped; the state of its rows k*B..(k+1)*B-1 in
    a loop of B robots seeded with those seeds goes on as those rows of the batch do."""
    big = _seeded(case, SEEDS)
    mixes = _mixes(110, 2 * B)
    _drive(big, mixes[:50])
    state = big.state_dict()
    alone = []
    for k in range(2):
        rows = np.arange(k * B, (k + 1) * B)
        small = _seeded(case, SEEDS[rows])
        small.load_state_dict(select_robots(state, rows))
        alone.append((rows, small))
    trace = _drive(big, mixes[50:])
    final = big.state_dict()
    for rows, small in alone:
        _assert_same(trace, _drive(small, mixes[50:, rows]), rows)
        _assert_states_equal(select_robots(final, rows), small.state_dict())


@pytest.mark.parametrize("case", ["hard", "latency", "free_camera"])
def test_seeds_joined_into_a_batch_go_on_there_as_alone(case):
    """Two loops of B robots, stepped; their states merged into the rows of a loop of 2B
    robots go on there as each goes on alone."""
    mixes = _mixes(100, 2 * B)
    halves = [np.arange(B), np.arange(B, 2 * B)]
    smalls = []
    for rows in halves:
        small = _seeded(case, SEEDS[rows])
        _drive(small, mixes[:45, rows])
        smalls.append(small)
    big = _seeded(case, np.array([90, 91, 92, 93, 94, 95]))
    state = big.state_dict()
    for rows, small in zip(halves, smalls, strict=True):
        state = merge_robots(state, rows, small.state_dict())
    big.load_state_dict(state)
    trace = _drive(big, mixes[45:])
    for rows, small in zip(halves, smalls, strict=True):
        _assert_same(trace, _drive(small, mixes[45:, rows]), rows)
