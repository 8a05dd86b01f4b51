"""A state is checked entry by entry against its spec (names, types, dtypes, shapes, bounds),
and the state of some robots is cut out of a batch's and put back row for row."""

import numpy as np
import pytest

from vbc_trl.sim.state import (
    ArraysState,
    array,
    check_state,
    merge_robots,
    part,
    prefixed,
    scalar,
    select_robots,
)

SPEC = {
    "pose": array(np.float64, 3, 2),
    "count": array(np.int64, 3, low=0, high=9),
    "found": array(np.bool_, 3, 4),
    "words": array(np.int64, 3, 2, low=np.array([0, -5]), high=np.array([1, 5])),
    "seen": scalar(bool),
}


def _state() -> dict:
    return {"pose": np.arange(6.0).reshape(3, 2), "count": np.array([0, 4, 9]),
            "found": np.eye(3, 4, dtype=bool), "words": np.array([[0, -5], [1, 5], [1, 0]]), "seen": True}


def test_a_state_of_the_spec_passes():
    check_state(_state(), SPEC)


@pytest.mark.parametrize(("change", "message"), [
    ({"extra": np.zeros(3)}, "entry 'extra' is not allowed"),
    ({"pose": np.zeros((3, 2), np.float32)}, "entry 'pose' is a float32 array of shape \\(3, 2\\): must be a float64"),
    ({"pose": np.zeros((4, 2))}, "entry 'pose' is a float64 array of shape \\(4, 2\\)"),
    ({"pose": np.zeros((10**6, 2))}, "entry 'pose' is a float64 array of shape \\(1000000, 2\\)"),
    ({"pose": [[0.0, 0.0]] * 3}, "entry 'pose' is a list"),
    ({"count": np.array([0.0, 1.0, np.nan])}, "entry 'count' is a float64 array"),
    ({"count": np.array([0, 10, 1])}, "entry 'count' holds a value above 9"),
    ({"count": np.array([0, -1, 1])}, "entry 'count' holds a value below 0"),
    ({"words": np.array([[2, 0], [0, 0], [0, 0]])}, "entry 'words' holds a value above its bound \\[1, 5\\]"),
    ({"seen": 1}, "entry 'seen' is an int: must be a bool"),
    ({"seen": float("nan")}, "entry 'seen' is a float: must be a bool"),
])
def test_an_entry_off_the_spec_is_refused_by_name(change, message):
    with pytest.raises(ValueError, match=message):
        check_state({**_state(), **change}, SPEC)


def test_a_missing_entry_is_refused_by_name():
    state = _state()
    del state["found"]
    with pytest.raises(ValueError, match="entry 'found' is missing: must be a bool array of shape \\(3, 4\\)"):
        check_state(state, SPEC)


def test_an_int_scalar_is_no_bool_and_a_float_scalar_is_finite():
    spec = {"n": scalar(int, low=0), "x": scalar(float)}
    check_state({"n": 3, "x": 0.5}, spec)
    with pytest.raises(ValueError, match="entry 'n' is a bool: must be an int"):
        check_state({"n": True, "x": 0.5}, spec)
    with pytest.raises(ValueError, match="entry 'x'=nan is not allowed"):
        check_state({"n": 3, "x": float("nan")}, spec)
    with pytest.raises(ValueError, match="entry 'n' holds a value below 0"):
        check_state({"n": -1, "x": 0.5}, spec)


def test_a_state_that_is_no_mapping_is_refused():
    with pytest.raises(ValueError, match="state is a list: must be a mapping"):
        check_state([1, 2], SPEC)


def test_prefixed_and_part_undo_each_other():
    state = {"a": 1, **prefixed("sim", {"pose": 2, "streams.rows": 3})}
    assert state == {"a": 1, "sim.pose": 2, "sim.streams.rows": 3}
    assert part(state, "sim") == {"pose": 2, "streams.rows": 3}
    assert part(state, "si") == {}


def test_select_then_merge_gives_the_state_back_row_for_row():
    state = _state()
    rows = [2, 0]
    some = select_robots(state, rows)
    np.testing.assert_array_equal(some["pose"], [[4.0, 5.0], [0.0, 1.0]])
    assert some["seen"] is True
    changed = {**some, "pose": some["pose"] + 100.0}
    merged = merge_robots(state, rows, changed)
    np.testing.assert_array_equal(merged["pose"], [[100.0, 101.0], [2.0, 3.0], [104.0, 105.0]])
    np.testing.assert_array_equal(state["pose"], np.arange(6.0).reshape(3, 2))  # the input is left as it was
    again = merge_robots(state, rows, some)
    for name in state:
        np.testing.assert_array_equal(again[name], state[name])


@pytest.mark.parametrize("rows", [[0, 0], [3], [-1], [0.5], [[0, 1]]])
def test_rows_must_be_distinct_robots_of_the_state(rows):
    with pytest.raises(ValueError, match="rows="):
        select_robots(_state(), rows)


def test_a_part_must_hold_the_same_entries_in_the_rows_shape():
    state = _state()
    some = select_robots(state, [1])
    with pytest.raises(ValueError, match="extra: \\[\\], missing: \\['seen'\\]"):
        merge_robots(state, [1], {k: v for k, v in some.items() if k != "seen"})
    with pytest.raises(ValueError, match="entry 'pose' of the robots' state is a float64 array of shape \\(2, 2\\)"):
        merge_robots(state, [1], {**some, "pose": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="entry 'count' of the robots' state is a float64 array"):
        merge_robots(state, [1], {**some, "count": np.zeros(1)})


def test_arrays_of_a_state_lead_with_the_same_robots():
    with pytest.raises(ValueError, match="the same number of robots, not \\[2, 3\\]"):
        select_robots({**_state(), "pose": np.zeros((2, 2))}, [0])


def test_an_arrays_state_is_copies_of_its_arrays():
    class Poses(ArraysState):
        state_arrays = ("pose", "twist")

        def __init__(self):
            self.pose, self.twist = np.zeros((2, 3)), np.ones((2, 6))

    poses = Poses()
    spec = poses.state_spec()
    assert spec == {"pose": array(np.float64, 2, 3), "twist": array(np.float64, 2, 6)}
    state = poses.state_dict()
    poses.pose[0, 0] = 5.0
    assert state["pose"][0, 0] == 0.0
    other = Poses()
    given = {"pose": np.full((2, 3), 2.0), "twist": np.zeros((2, 6))}
    other.load_state_dict(given)
    given["pose"][:] = 9.0
    np.testing.assert_array_equal(other.pose, np.full((2, 3), 2.0))
