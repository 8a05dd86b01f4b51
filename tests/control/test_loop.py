"""The closed loop without TorchRL: the servo law's command goes through the dynamics
(saturation, acceleration limit, latency, noise, slip) to the robot, the observation and
reward of each cycle are the signals' (eqs. 15 and 17), and ``make_loop`` splits its options."""

from dataclasses import replace

import numpy as np
import pytest

from vbc_trl.control.law import control_law
from vbc_trl.control.loop import ServoLoop, make_loop
from vbc_trl.sim.dynamics import DynamicsConfig
from vbc_trl.sim.motion import integrate_twist
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.sim_config import SimConfig
from vbc_trl.sim.simulator import ServoSimulator
from vbc_trl.sim.target import camera_frame_points
from vbc_trl.store.options import OptionError

INF = float("inf")


def _loop(batch_size=1, seed=0, scenario="paper", gain=0.35, ideal=False, **dynamics) -> ServoLoop:
    """A small analytic loop; ``dynamics`` overrides fields of the default (or ``ideal``) config."""
    base = DynamicsConfig.ideal() if ideal else DynamicsConfig()
    config = SimConfig(scenario=scenario, features="analytic", width=160, height=120,
                       dynamics=replace(base, **dynamics))
    return ServoLoop(ServoSimulator(config, batch_size=batch_size, seed=seed), gain=gain)


def _true_features(sim, pose):
    points = camera_frame_points(pose, sim.scenario.target, camera_height())
    return sim.camera.project(points)


def _command(loop, m, x, gain):
    sim = loop.sim
    return control_law(m.s, sim.s_star, m.depth, sim.camera, x, gain, depth_star=sim.depth_star)


def test_speed_saturation_keeps_direction():
    loop = _loop(ideal=True, max_linear_speed=0.8, max_angular_speed=1.0, gain=40.0)
    command = _command(loop, loop.reset().measurement, 1.0, 40.0)[0]
    assert np.hypot(*command[:2]) > 0.8 and abs(command[2]) > 1.0  # both limits bite
    twist = loop.step(1.0).measurement.twist[0]
    assert np.hypot(*twist[:2]) == pytest.approx(0.8, rel=1e-12)
    assert abs(twist[2]) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(twist[:2] / 0.8, command[:2] / np.hypot(*command[:2]), rtol=1e-12)
    assert np.sign(twist[2]) == np.sign(command[2])


def test_acceleration_limit_holds_per_cycle():
    loop = _loop(ideal=True, max_linear_speed=0.8, max_angular_speed=1.0, max_linear_accel=1.0,
                 max_angular_accel=2.0, gain=5.0)
    loop.reset()
    previous = np.zeros(3)
    step = np.array([1.0, 1.0, 2.0]) * loop.config.control_period
    reached = np.zeros(3, dtype=bool)
    for _ in range(30):
        m = loop.step(1.0).measurement
        if m.lost[0]:
            break
        delta = np.abs(m.twist[0] - previous)
        assert np.all(delta <= step + 1e-12), delta
        reached |= np.isclose(delta, step, rtol=1e-9)
        previous = m.twist[0]
    assert reached[:2].any() and reached[2]  # the limit was active, not just respected


def test_latency_of_one_cycle():
    """With latency 1 the controller sees the features of the previous cycle's pose; with
    latency 0 those of the current pose. Both start alike, so they part after one cycle."""
    delayed, direct = _loop(ideal=True, latency_cycles=1), _loop(ideal=True, latency_cycles=0)
    md, m0 = delayed.reset().measurement, direct.reset().measurement
    np.testing.assert_array_equal(md.s, m0.s)
    previous_pose = md.pose.copy()
    commands = []
    for k in range(6):
        # the command of this cycle comes from what the controller sees now
        commands.append(_command(delayed, md, 0.5, 0.35))
        md, m0 = delayed.step(0.5).measurement, direct.step(0.5).measurement
        np.testing.assert_allclose(md.twist, commands[-1], rtol=1e-12)
        # what the delayed controller sees is the image of the pose one cycle back ...
        np.testing.assert_allclose(md.s[0], _true_features(delayed.sim, previous_pose[0]), atol=1e-9)
        # ... while the direct one sees its current pose
        np.testing.assert_allclose(m0.s[0], _true_features(direct.sim, m0.pose[0]), atol=1e-9)
        previous_pose = md.pose.copy()
        if k == 0:
            np.testing.assert_array_equal(md.pose, m0.pose)  # same first command
    # the first two commands of the delayed run are equal (it saw the start twice)
    np.testing.assert_array_equal(commands[0], commands[1])
    assert not np.allclose(md.pose, m0.pose)


def test_noise_statistics():
    B = 400
    loop = _loop(batch_size=B, latency_cycles=0, pixel_noise_std=0.5, depth_noise_std=0.01,
                 slip_std=0.05, max_linear_speed=INF, max_angular_speed=INF,
                 max_linear_accel=INF, max_angular_accel=INF)
    sim = loop.sim
    m = loop.reset().measurement
    truth = _true_features(sim, m.pose[0])
    pixel = (m.s - truth).ravel()
    depth = (m.depth - sim.depth_star).ravel()
    assert np.std(pixel) == pytest.approx(0.5, rel=0.2)
    assert abs(pixel.mean()) < 0.05
    assert np.std(depth) == pytest.approx(0.01, rel=0.2)
    slip = (loop.step(0.5).measurement.twist / _command(loop, m, 0.5, 0.35) - 1.0).ravel()
    assert np.std(slip) == pytest.approx(0.05, rel=0.2)
    assert abs(slip.mean()) < 0.01


def test_noise_off_is_exact():
    loop = _loop(ideal=True)
    m = loop.reset().measurement
    np.testing.assert_array_equal(m.s[0], _true_features(loop.sim, m.pose[0]))
    twist = loop.step(0.3).measurement.twist
    command = _command(loop, m, 0.3, 0.35)
    np.testing.assert_array_equal(twist, command)
    np.testing.assert_allclose(loop.sim.pose, integrate_twist(m.pose, command, 0.1, 4), atol=1e-15)


def test_per_robot_mix_and_gain_reach_each_robot():
    """A batch with a mix and a gain per robot gives each robot the command it would get
    alone with that mix and gain."""
    loop = _loop(batch_size=3, scenario="random", ideal=True)
    m = loop.reset().measurement
    mixes, gains = np.array([0.0, 0.5, 1.0]), np.array([0.2, 0.35, 0.9])
    twist = loop.step(mixes, gains).measurement.twist
    for b in range(3):
        one = control_law(m.s[b], loop.sim.s_star, m.depth[b], loop.sim.camera, mixes[b],
                          gains[b], depth_star=loop.sim.depth_star)
        np.testing.assert_allclose(twist[b], one, rtol=1e-12)


def test_robot_that_lost_a_feature_gets_no_command():
    """With a marker not measured (NaN) the servo law cannot run: the command is zero."""
    loop = _loop(batch_size=2, ideal=True)
    loop.reset()
    loop.sim.measurement.s[1, 2] = np.nan
    command, gain = loop.command(0.5)
    assert np.all(command[1] == 0) and np.any(command[0] != 0)
    assert np.isnan(gain[1]) and gain[0] == 0.35


def test_adaptive_gain_and_sequencing_in_the_loop():
    """An adaptive gain is evaluated at ||e1||_inf of each robot; with sequencing the first
    command is zero (e1 - e1(0)) and later ones add back lambda e1(0) exp(-mu t)."""
    from vbc_trl.control.gains import AdaptiveGain
    from vbc_trl.control.law import servo_direction

    loop = _loop(batch_size=2, scenario="random", ideal=True)
    law = AdaptiveGain(2.0, 0.2, 50.0)
    m = loop.reset().measurement
    e1 = servo_direction(m.s, loop.sim.s_star, m.depth, loop.sim.camera, 1.0, loop.sim.depth_star)
    command, gain = loop.command(1.0, law)
    np.testing.assert_allclose(gain, law(np.abs(e1).max(-1)), rtol=1e-15)
    np.testing.assert_allclose(command, -gain[:, None] * e1, rtol=1e-15)
    first, _ = loop.command(1.0, law, mu=4.0)
    np.testing.assert_allclose(first, 0.0, atol=1e-15)
    m = loop.step(1.0, law, mu=4.0).measurement
    e1_next = servo_direction(m.s, loop.sim.s_star, m.depth, loop.sim.camera, 1.0, loop.sim.depth_star)
    later, lam = loop.command(1.0, law, mu=4.0)
    expected = -lam[:, None] * e1_next + lam[:, None] * e1 * np.exp(-4.0 * 0.1)
    np.testing.assert_allclose(later, expected, rtol=1e-12)


def test_cycle_carries_the_mix_observation_and_reward():
    loop = _loop(batch_size=2, scenario="random")
    first = loop.reset()
    assert np.isnan(first.mix).all() and first.reward is None
    assert first.observation.shape == (2, 4) and np.all(first.observation[:, [1, 3]] == 0)
    cycle = loop.step(np.array([0.25, 0.75]))
    np.testing.assert_array_equal(cycle.mix, [0.25, 0.75])
    assert cycle.reward.shape == (2,) and np.all(cycle.reward < 0)
    np.testing.assert_array_equal(cycle.done, cycle.terminated | cycle.measurement.truncated)


def test_make_loop_splits_loop_and_simulator_options():
    loop = make_loop("paper", "analytic", gain=0.7, reward_scale=3.0, width=160, height=120)
    assert loop.gain == 0.7 and loop.signals.reward_scale == 3.0 and loop.config.width == 160
    with pytest.raises(OptionError, match="unknown option.*nope"):
        make_loop("paper", "analytic", nope=1)
    with pytest.raises(ValueError, match="gain=-1.0 is not allowed"):
        make_loop("paper", "analytic", gain=-1.0)


def test_preference_weights_are_drawn_per_episode_seen_and_priced():
    """With ``w_fluctuation_max`` each episode draws its weight in the range from its robot's
    stream (so robot r of a batch draws what a batch-1 loop seeded ``seed + r`` draws), the
    preference observation ends with it, and the fluctuation term is minus that robot's
    weight times the L1 change of its executed twist."""
    def loop(batch_size, seed):
        return make_loop("hard", "analytic", seed, batch_size=batch_size, observation="preference",
                         w_fluctuation=0.5, w_fluctuation_max=4.0)

    batch = loop(3, 10)
    first = batch.reset()
    weights = first.observation[:, -1]
    assert first.observation.shape == (3, 8 + 3) and ((weights >= 0.5) & (weights <= 4.0)).all()
    assert len(set(weights.tolist())) == 3
    for r in range(3):
        alone = loop(1, 10 + r).reset()
        assert alone.observation[0, -1] == weights[r]
    twists = [np.zeros((3, 3))]
    for _ in range(3):
        cycle = batch.step(np.full(3, 0.5), gain=1.0)
        twists.append(cycle.measurement.twist)
        np.testing.assert_array_equal(cycle.observation[:, -1], weights)
    change = np.abs(twists[-1] - twists[-2]).sum(-1)
    np.testing.assert_allclose(cycle.terms.fluctuation, -weights * change, rtol=1e-12)
    again = batch.reset(np.array([True, False, False]))  # a new episode of robot 0 only
    assert again.observation[0, -1] != weights[0] and (again.observation[1:, -1] == weights[1:]).all()
    fixed = make_loop("hard", "analytic", 0, batch_size=2, observation="preference", w_fluctuation=2.0).reset()
    np.testing.assert_array_equal(fixed.observation[:, -1], [2.0, 2.0])
    with pytest.raises(ValueError, match="w_fluctuation_max=0.1 is not allowed"):
        make_loop("hard", "analytic", w_fluctuation=0.5, w_fluctuation_max=0.1)


def test_each_robot_of_a_batch_of_256_replays_the_same_robot_alone():
    """Robot r of a batch seeded ``seed`` runs exactly the episodes of a batch-1 loop seeded
    ``seed + r``, cycle for cycle and bit for bit, with every disturbance of ``hard`` on
    (random starts, latency, lag, depth error, noise, slip), per-episode weights and each
    robot reset on its own done: its noise blocks, starts and episode draws come from its
    own streams, and whole-batch shortcuts give each robot what it gets alone."""
    options = dict(observation="preference", w_fluctuation_max=0.5, step_cost=0.01)
    batch = make_loop("hard", "analytic", 7, batch_size=256, **options)
    robots = (0, 93, 255)
    alone = {r: make_loop("hard", "analytic", 7 + r, batch_size=1, **options) for r in robots}

    def rows(cycle, b):
        m = cycle.measurement
        return [m.s[b], m.depth[b], m.pose[b], m.twist[b], m.error_px[b], m.lost[b], m.success[b],
                cycle.observation[b]] + ([] if cycle.reward is None else [cycle.reward[b], cycle.gain[b]])

    cycle = batch.reset()
    single = {r: loop.reset() for r, loop in alone.items()}
    gains = np.linspace(0.2, 2.0, 256)
    episodes = 0
    for _ in range(400):
        mixes = (np.arange(256) % 5) / 4.0
        cycle = batch.step(mixes, gains)
        for r, loop in alone.items():
            single[r] = loop.step(mixes[r : r + 1], gains[r : r + 1])
            for ours, theirs in zip(rows(cycle, r), rows(single[r], 0), strict=True):
                assert np.array_equal(ours, theirs, equal_nan=True)
        if cycle.done.any():
            episodes += int(cycle.done[list(robots)].sum())
            cycle = batch.reset(cycle.done)
            for r, loop in alone.items():
                if single[r].done[0]:
                    single[r] = loop.reset()
                    for ours, theirs in zip(rows(cycle, r), rows(single[r], 0), strict=True):
                        assert np.array_equal(ours, theirs, equal_nan=True)
    assert episodes >= 3 * len(robots)  # several resets of each compared robot
