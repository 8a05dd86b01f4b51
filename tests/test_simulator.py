"""The servo loop without TorchRL: seeding, the dynamics stage (saturation, acceleration limit,
latency, noise, slip), partial resets and invisible starts."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vbc_trl import DynamicsConfig, ServoSimulator, SimConfig, StartNotVisibleError, control_law
from vbc_trl.scene import camera_frame_points
from vbc_trl.simulator import CAMERA_HEIGHT, integrate_twist

INF = float("inf")


def _sim(
    batch_size=1, seed=0, scenario="paper", features="analytic", gain=0.35, ideal=False, **dynamics
):
    """A small simulator; ``dynamics`` overrides fields of the default (or ``ideal``) config."""
    motion = "pybullet" if features == "rendered" else "kinematic"
    base = DynamicsConfig.ideal() if ideal else DynamicsConfig()
    config = SimConfig(
        scenario=scenario,
        features=features,
        motion=motion,
        width=160,
        height=120,
        gain=gain,
        dynamics=replace(base, **dynamics),
    )
    return ServoSimulator(config, batch_size=batch_size, seed=seed)


def _true_features(sim, pose):
    points = camera_frame_points(pose, sim.scenario.target, CAMERA_HEIGHT)
    return sim.camera.project(points)


def _rollout(sim, steps=15, mix=0.5):
    out = [sim.reset()]
    for _ in range(steps):
        out.append(sim.step(mix))
    return out


def _equal(a, b):
    return all(
        np.array_equal(
            getattr(x, f),
            getattr(y, f),
            equal_nan=f not in ("found", "lost", "success", "truncated", "cycle"),
        )
        for x, y in zip(a, b, strict=True)
        for f in ("s", "depth", "found", "pose", "twist", "error_px", "cycle", "lost", "success")
    )


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_same_seed_same_rollout_different_seed_differs(features):
    runs = {}
    for seed in (0, 0, 1):
        sim = _sim(batch_size=2, seed=seed, scenario="random", features=features)
        runs.setdefault(seed, []).append(_rollout(sim, steps=8 if features == "rendered" else 15))
        sim.close()
    assert _equal(runs[0][0], runs[0][1])
    assert not np.array_equal(runs[0][0][0].pose, runs[1][0][0].pose)  # other starts
    assert not np.array_equal(runs[0][0][-1].s, runs[1][0][-1].s)


def test_same_seed_differs_only_through_noise_with_fixed_start():
    """Fixed start (paper scenario): two seeds see the same start but different noise."""
    a, b = _sim(seed=0), _sim(seed=1)
    ra, rb = _rollout(a), _rollout(b)
    np.testing.assert_array_equal(ra[0].pose, rb[0].pose)
    assert not np.array_equal(ra[0].s, rb[0].s)
    assert not np.array_equal(ra[-1].pose, rb[-1].pose)


def test_speed_saturation_keeps_direction():
    sim = _sim(ideal=True, max_linear_speed=0.8, max_angular_speed=1.0, gain=40.0)
    m = sim.reset()
    command = control_law(
        m.s, sim.s_star, m.depth, sim.camera, 1.0, 40.0, depth_star=sim.depth_star
    )[0]
    assert np.hypot(*command[:2]) > 0.8 and abs(command[2]) > 1.0  # both limits bite
    twist = sim.step(1.0).twist[0]
    assert np.hypot(*twist[:2]) == pytest.approx(0.8, rel=1e-12)
    assert abs(twist[2]) == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(twist[:2] / 0.8, command[:2] / np.hypot(*command[:2]), rtol=1e-12)
    assert np.sign(twist[2]) == np.sign(command[2])


def test_acceleration_limit_holds_per_cycle():
    sim = _sim(
        ideal=True,
        max_linear_speed=0.8,
        max_angular_speed=1.0,
        max_linear_accel=1.0,
        max_angular_accel=2.0,
        gain=5.0,
    )
    sim.reset()
    previous = np.zeros(3)
    step = np.array([1.0, 1.0, 2.0]) * sim.config.control_period
    reached = np.zeros(3, dtype=bool)
    for _ in range(30):
        m = sim.step(1.0)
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
    delayed, direct = _sim(ideal=True, latency_cycles=1), _sim(ideal=True, latency_cycles=0)
    md, m0 = delayed.reset(), direct.reset()
    np.testing.assert_array_equal(md.s, m0.s)
    previous_pose = md.pose.copy()
    commands = []
    for k in range(6):
        # the command of this cycle comes from what the controller sees now
        commands.append(
            control_law(
                md.s,
                delayed.s_star,
                md.depth,
                delayed.camera,
                0.5,
                0.35,
                depth_star=delayed.depth_star,
            )
        )
        md, m0 = delayed.step(0.5), direct.step(0.5)
        np.testing.assert_allclose(md.twist, commands[-1], rtol=1e-12)
        # what the delayed controller sees is the image of the pose one cycle back ...
        np.testing.assert_allclose(md.s[0], _true_features(delayed, previous_pose[0]), atol=1e-9)
        # ... while the direct one sees its current pose
        np.testing.assert_allclose(m0.s[0], _true_features(direct, m0.pose[0]), atol=1e-9)
        # and ``found`` is from the newest image in both
        previous_pose = md.pose.copy()
        if k == 0:
            np.testing.assert_array_equal(md.pose, m0.pose)  # same first command
    # the first two commands of the delayed run are equal (it saw the start twice)
    np.testing.assert_array_equal(commands[0], commands[1])
    assert not np.allclose(md.pose, m0.pose)


def test_noise_statistics():
    B = 400
    sim = _sim(
        batch_size=B,
        latency_cycles=0,
        pixel_noise_std=0.5,
        depth_noise_std=0.01,
        slip_std=0.05,
        max_linear_speed=INF,
        max_angular_speed=INF,
        max_linear_accel=INF,
        max_angular_accel=INF,
    )
    m = sim.reset()
    truth = _true_features(sim, m.pose[0])
    pixel = (m.s - truth).ravel()
    depth = (m.depth - sim.depth_star).ravel()
    assert np.std(pixel) == pytest.approx(0.5, rel=0.2)
    assert abs(pixel.mean()) < 0.05
    assert np.std(depth) == pytest.approx(0.01, rel=0.2)
    command = control_law(
        m.s, sim.s_star, m.depth, sim.camera, 0.5, 0.35, depth_star=sim.depth_star
    )
    slip = (sim.step(0.5).twist / command - 1.0).ravel()
    assert np.std(slip) == pytest.approx(0.05, rel=0.2)
    assert abs(slip.mean()) < 0.01


def test_noise_off_is_exact():
    sim = _sim(ideal=True)
    m = sim.reset()
    np.testing.assert_array_equal(m.s[0], _true_features(sim, m.pose[0]))
    np.testing.assert_array_equal(m.depth[0], np.full(4, sim.depth_star))
    twist = sim.step(0.3).twist
    command = control_law(
        m.s, sim.s_star, m.depth, sim.camera, 0.3, 0.35, depth_star=sim.depth_star
    )
    np.testing.assert_array_equal(twist, command)
    np.testing.assert_allclose(sim.pose, integrate_twist(m.pose, command, 0.1, 4), atol=1e-15)


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_partial_reset_leaves_the_others_untouched(features):
    """Robots 0 and 2 of a batch of 3 continue exactly as in an untouched twin run, with every
    disturbance on: each robot draws its noise from its own stream, so robot 1's reset takes
    nothing from theirs."""
    kw = dict(batch_size=3, scenario="random", features=features)
    a, b = _sim(**kw), _sim(**kw)
    a.reset(), b.reset()
    for _ in range(4):
        a.step(np.array([0.2, 0.5, 0.9])), b.step(np.array([0.2, 0.5, 0.9]))
    before = a.measurement
    start = np.array([[9.0, 9.0, 9.0], [0.2, 0.3, 0.1], [9.0, 9.0, 9.0]])  # rows 0, 2 ignored
    m = a.reset(mask=np.array([False, True, False]), starts=start)
    keep = [0, 2]
    np.testing.assert_array_equal(m.pose[1], start[1])
    assert m.cycle[1] == 0 and np.all(m.twist[1] == 0)
    for name in ("s", "depth", "found", "pose", "twist", "cycle", "error_px"):
        np.testing.assert_array_equal(
            getattr(m, name)[keep], getattr(before, name)[keep], err_msg=name
        )
    for _ in range(5):
        ma, mb = a.step(np.array([0.2, 0.5, 0.9])), b.step(np.array([0.2, 0.5, 0.9]))
        for name in ("s", "pose", "twist", "cycle", "error_px"):
            np.testing.assert_array_equal(
                getattr(ma, name)[keep], getattr(mb, name)[keep], err_msg=name
            )
    a.close(), b.close()


def test_start_not_visible_raises_naming_the_pose():
    sim = _sim()
    with pytest.raises(StartNotVisibleError, match=r"x=3\.0000 m, y=-1\.5000 m, yaw=45\.00 deg"):
        sim.reset(starts=np.array([[3.0, -1.5, math.radians(45.0)]]))
    assert issubclass(StartNotVisibleError, ValueError)


def test_given_start_is_used():
    sim = _sim(ideal=True)
    start = np.array([[0.2, 0.25, 0.4]])
    m = sim.reset(starts=start)
    np.testing.assert_array_equal(m.pose, start)
    np.testing.assert_allclose(m.s[0], _true_features(sim, start[0]), atol=1e-12)


def test_windowed_rendering_and_cropped_extraction_see_what_the_full_image_sees():
    """The default rendered path (marker window, cropped extraction) against the full
    render and full-image extraction, over a rollout from random starts."""

    def rollout(**options):
        config = SimConfig(
            scenario="random", features="rendered", motion="pybullet", width=160, height=120,
            **options,
        )
        sim = ServoSimulator(config, batch_size=2, seed=4)
        try:
            return _rollout(sim, steps=10, mix=0.3)
        finally:
            sim.close()

    assert _equal(rollout(), rollout(render_window="full", extractor_crop=False))


def test_render_window_is_checked():
    with pytest.raises(ValueError, match="render_window='all' is not allowed: choose one of full"):
        SimConfig(render_window="all")
