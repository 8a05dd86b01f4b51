"""The dynamics stages in closed form: saturation keeps the direction, the acceleration limit
clips the change per cycle, slip multiplies, the sensor delays by whole cycles and adds
noise; and how the options name a configuration."""

import numpy as np
import pytest

from vbc_trl.sim.dynamics import ActuationStage, CycleNoise, DynamicsConfig, SensorStage
from vbc_trl.sim.motion import saturate_planar
from vbc_trl.store.options import OptionError

INF = float("inf")


def _config(**fields):
    return DynamicsConfig(**{**vars(DynamicsConfig.ideal()), **fields})


def _planar(config, batch_size):
    return ActuationStage(config, batch_size, 0.1, saturate=saturate_planar,
                          linear_axes=np.array([True, True, False]))


def test_saturation_scales_the_linear_part_and_clips_the_angular_one():
    stage = _planar(_config(max_linear_speed=0.5, max_angular_speed=0.2), 2)
    out = stage(np.array([[0.6, 0.8, 0.5], [0.1, 0.1, -0.1]]), np.zeros((2, 3)))
    np.testing.assert_allclose(out[0], [0.3, 0.4, 0.2])  # |v| 1 -> 0.5, direction kept
    np.testing.assert_allclose(out[1], [0.1, 0.1, -0.1])  # within the limits: untouched


def test_acceleration_limit_is_against_the_last_executed_twist():
    stage = _planar(_config(max_linear_accel=1.0, max_angular_accel=2.0), 1)
    command = np.array([[1.0, -1.0, 1.0]])
    first = stage(command, np.zeros((1, 3)))
    np.testing.assert_allclose(first, [[0.1, -0.1, 0.2]])
    np.testing.assert_allclose(stage(command, np.zeros((1, 3))), [[0.2, -0.2, 0.4]])
    stage.reset(np.array([True]))
    np.testing.assert_allclose(stage(command, np.zeros((1, 3))), first)


def test_slip_multiplies_each_axis():
    stage = _planar(_config(slip_std=0.1), 1)
    out = stage(np.array([[0.2, 0.1, 0.3]]), np.array([[1.0, -2.0, 0.5]]))
    np.testing.assert_allclose(out, [[0.2 * 1.1, 0.1 * 0.8, 0.3 * 1.05]])


def test_sensor_delays_by_the_latency_and_adds_noise():
    sensor = SensorStage(_config(latency_cycles=2, pixel_noise_std=0.5, depth_noise_std=0.01), 1, 4)
    n = 4

    def frame(k):
        return np.full((1, n, 2), float(k)), np.full((1, n), 2.0 + k), np.ones((1, n), bool)

    noise = CycleNoise.from_rows(np.ones((1, CycleNoise.width(n))), n)
    s0, d0 = sensor.reset(np.array([0]), *frame(0), noise)
    np.testing.assert_allclose(s0, 0.5)  # frame 0 plus 0.5 px of noise
    np.testing.assert_allclose(d0, 2.01)  # its depth 2 m plus 0.01 m
    seen = [sensor(*frame(k), noise) for k in range(1, 6)]
    # frames 0, 0, 1, 2, 3: pixels plus 0.5, depths 2 + k plus 0.01
    assert [s[0, 0, 0] for s, _, _ in seen] == pytest.approx([0.5, 0.5, 1.5, 2.5, 3.5])
    assert [d[0, 0] for _, d, _ in seen] == pytest.approx([2.01, 2.01, 3.01, 4.01, 5.01])


def test_lag_is_a_first_order_filter():
    """With time constant tau, the executed twist covers 1 - exp(-dt / tau) of the remaining
    way to a constant command each cycle: after k cycles, 1 - exp(-k dt / tau) of it."""
    stage = _planar(_config(lag_s=0.3), 1)
    command = np.array([[0.2, -0.1, 0.4]])
    for k in range(1, 6):
        out = stage(command, np.zeros((1, 3)))
        np.testing.assert_allclose(out, command * (1 - np.exp(-k * 0.1 / 0.3)), rtol=1e-12)


def test_depth_error_scales_the_depth_the_controller_gets():
    sensor = SensorStage(_config(depth_error=0.3), 2, 2)
    n = 2
    s, depth, found = np.zeros((2, n, 2)), np.full((2, n), 2.0), np.ones((2, n), bool)
    noise = CycleNoise.from_rows(np.zeros((2, CycleNoise.width(n))), n)
    _, seen = sensor.reset(np.arange(2), s, depth, found, noise, depth_scale=np.array([0.8, 1.25]))
    np.testing.assert_allclose(seen, [[1.6, 1.6], [2.5, 2.5]])
    np.testing.assert_allclose(sensor(s, depth, found, noise)[1], [[1.6, 1.6], [2.5, 2.5]])


def test_cycle_noise_splits_one_row_into_its_draws():
    n = 3
    rows = np.arange(CycleNoise.width(n), dtype=float)[None]
    noise = CycleNoise.from_rows(rows, n)
    assert CycleNoise.width(n) == 18
    assert CycleNoise.width(n, twist_dim=6) == 21
    np.testing.assert_array_equal(noise.slip, [[0, 1, 2]])
    np.testing.assert_array_equal(noise.extractor.ravel(), np.arange(3, 9))
    np.testing.assert_array_equal(noise.pixel.ravel(), np.arange(9, 15))
    np.testing.assert_array_equal(noise.depth.ravel(), np.arange(15, 18))


def test_config_from_options_and_its_checks():
    assert DynamicsConfig.from_option("on") == DynamicsConfig() == DynamicsConfig.from_option(None)
    assert DynamicsConfig.from_option("off") == DynamicsConfig.ideal() == DynamicsConfig.from_option(False)
    assert DynamicsConfig.from_option({"latency_cycles": 3}).latency_cycles == 3
    with pytest.raises(OptionError, match="dynamics='sometimes' is not allowed"):
        DynamicsConfig.from_option("sometimes")
    with pytest.raises(ValueError, match="dynamics.slip_std=-0.1 is not allowed"):
        DynamicsConfig(slip_std=-0.1)
    with pytest.raises(ValueError, match="latency_cycles=1.5 is not allowed"):
        DynamicsConfig(latency_cycles=1.5)
    with pytest.raises(ValueError, match=r"depth_error=1.0 is not allowed: must be < 1"):
        DynamicsConfig(depth_error=1.0)
    assert DynamicsConfig(depth_error=0.99).depth_error == 0.99
    assert DynamicsConfig.ideal().max_linear_speed == INF
