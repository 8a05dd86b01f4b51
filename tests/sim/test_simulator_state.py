"""A simulator without PyBullet scenes gives its state as arrays (and one scalar) and a
simulator of the same config goes on from it bit-identically; a state off its spec is refused
by name before anything changes."""

import numpy as np
import pytest

from vbc_trl.sim.simulator import make_sim


def _sim(scenario="hard", seed=0, batch_size=2):
    return make_sim(scenario, "analytic", seed, batch_size=batch_size, max_steps=15)


def _run(sim, commands: np.ndarray) -> list[np.ndarray]:
    """Each command row ``(B, D)``, then a reset of the robots whose episode ended."""
    out = []
    for command in commands:
        m = sim.step(command)
        out += [m.s.copy(), m.pose.copy(), m.twist.copy(), m.depth.copy()]
        ended = m.lost | m.success | m.truncated
        out.append(sim.reset(ended).s.copy())
    return out


@pytest.mark.parametrize("scenario", ["hard", "visp_random"])
def test_a_simulator_goes_on_from_its_state(scenario):
    sim = _sim(scenario, seed=3)
    sim.reset()
    D = sim.motion.twist_dim
    commands = np.random.default_rng(0).normal(scale=0.1, size=(70, 2, D))
    _run(sim, commands[:30])
    other = _sim(scenario, seed=50)
    other.load_state_dict(sim.state_dict())
    for a, b in zip(_run(sim, commands[30:]), _run(other, commands[30:]), strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_state_names_its_parts():
    sim = _sim()
    sim.reset()
    names = set(sim.state_dict())
    assert {"pose", "measurement.s", "fresh.found", "motion.pose", "actuation.previous", "sensor.queue_s",
            "streams.rows", "fixed_start_seen"} <= names
    assert names == set(sim.state_spec())


def test_no_state_before_the_first_reset():
    with pytest.raises(ValueError, match="a simulator has no state before its first reset"):
        _sim().state_dict()


def test_a_state_off_the_spec_is_refused_before_anything_changes():
    sim = _sim()
    sim.reset()
    state = sim.state_dict()
    other = _sim(seed=9)
    other.reset()
    before = other.state_dict()
    with pytest.raises(ValueError, match="simulator state entry 'sensor.depth_scale' is an int64 array of shape"):
        other.load_state_dict({**state, "sensor.depth_scale": np.array([1, 1])})
    for name, value in other.state_dict().items():
        np.testing.assert_array_equal(value, before[name])
