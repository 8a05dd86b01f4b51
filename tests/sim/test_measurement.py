"""A measurement says which robots the servo law can run for, and its state is its arrays."""

import numpy as np

from vbc_trl.sim.measurement import Measurement
from vbc_trl.sim.state import check_state


def _measurement() -> Measurement:
    s = np.arange(2 * 3 * 2, dtype=float).reshape(2, 3, 2)
    depth = np.full((2, 3), 2.0)
    s[1, 2, 0] = np.nan
    false = np.zeros(2, bool)
    return Measurement(s=s, depth=depth, found=np.ones((2, 3), bool), pose=np.zeros((2, 3)), twist=np.ones((2, 3)),
                       error_px=np.array([1.0, np.nan]), cycle=np.array([4, 0]), lost=np.array([False, True]),
                       success=false, truncated=false)


def test_measured_needs_every_feature_and_depth_of_a_robot():
    m = _measurement()
    np.testing.assert_array_equal(m.measured, [True, False])
    m.s[1, 2, 0], m.depth[0, 1] = 1.0, np.inf
    np.testing.assert_array_equal(m.measured, [False, True])


def test_the_state_round_trips_into_copies():
    m = _measurement()
    state = m.state_dict()
    check_state(state, Measurement.state_spec(2, 3, pose_dim=3, twist_dim=3))
    back = Measurement.from_state(state)
    for name, value in state.items():
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
        assert getattr(back, name) is not value
    state["cycle"][0] = 99
    assert back.cycle[0] == 4
