"""The simulator without a controller: seeding, partial resets, given starts,
the rendered path's windowing, and the defaults ``make_sim`` owns."""

import sys

import numpy as np
import pytest

from vbc_trl.sim.dynamics import DynamicsConfig
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.sim_config import SimConfig
from vbc_trl.sim.simulator import ServoSimulator, make_sim
from vbc_trl.sim.target import camera_frame_points
from vbc_trl.store.options import OptionError

SMALL = dict(width=160, height=120)
#: A fixed twist per robot (vx, vy, wz), small enough to keep every marker in view.
TWISTS = np.array([[0.05, 0.02, 0.05], [-0.03, 0.04, -0.1], [0.02, -0.05, 0.08]])


def _rollout(sim, steps=15):
    out = [sim.reset()]
    for _ in range(steps):
        out.append(sim.step(TWISTS[: sim.batch_size]))
    return out


def _equal(a, b):
    return all(
        np.array_equal(getattr(x, f), getattr(y, f), equal_nan=f in ("s", "depth", "error_px"))
        for x, y in zip(a, b, strict=True)
        for f in ("s", "depth", "found", "pose", "twist", "error_px", "cycle", "lost", "success")
    )


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_same_seed_same_rollout_different_seed_differs(features):
    runs = {}
    for seed in (0, 0, 1):
        sim = make_sim("random", features, seed, batch_size=2, **SMALL)
        runs.setdefault(seed, []).append(_rollout(sim, steps=8 if features == "rendered" else 15))
        sim.close()
    assert _equal(runs[0][0], runs[0][1])
    assert not np.array_equal(runs[0][0][0].pose, runs[1][0][0].pose)  # other starts
    assert not np.array_equal(runs[0][0][-1].s, runs[1][0][-1].s)


def test_same_seed_differs_only_through_noise_with_fixed_start():
    """Fixed start (paper scenario): two seeds see the same start but different noise."""
    ra, rb = (_rollout(make_sim("paper", "analytic", seed, **SMALL)) for seed in (0, 1))
    np.testing.assert_array_equal(ra[0].pose, rb[0].pose)
    assert not np.array_equal(ra[0].s, rb[0].s)
    assert not np.array_equal(ra[-1].pose, rb[-1].pose)


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_partial_reset_leaves_the_others_untouched(features):
    """Robots 0 and 2 of a batch of 3 continue exactly as in an untouched twin run, with every
    disturbance on: each robot draws its noise from its own stream, so robot 1's reset takes
    nothing from theirs."""
    a, b = (make_sim("random", features, 0, batch_size=3, **SMALL) for _ in range(2))
    a.reset(), b.reset()
    for _ in range(4):
        a.step(TWISTS), b.step(TWISTS)
    before = a.measurement
    start = np.array([[9.0, 9.0, 9.0], [0.2, 0.3, 0.1], [9.0, 9.0, 9.0]])  # rows 0, 2 ignored
    m = a.reset(mask=np.array([False, True, False]), starts=start)
    keep = [0, 2]
    np.testing.assert_array_equal(m.pose[1], start[1])
    assert m.cycle[1] == 0 and np.all(m.twist[1] == 0)
    for name in ("s", "depth", "found", "pose", "twist", "cycle", "error_px"):
        np.testing.assert_array_equal(getattr(m, name)[keep], getattr(before, name)[keep], err_msg=name)
    for _ in range(5):
        ma, mb = a.step(TWISTS), b.step(TWISTS)
        for name in ("s", "pose", "twist", "cycle", "error_px"):
            np.testing.assert_array_equal(getattr(ma, name)[keep], getattr(mb, name)[keep], err_msg=name)
    a.close(), b.close()


def test_given_start_is_used_and_seen_without_noise_when_dynamics_are_off():
    sim = make_sim("paper", "analytic", dynamics="off", **SMALL)
    start = np.array([[0.2, 0.25, 0.4]])
    m = sim.reset(starts=start)
    np.testing.assert_array_equal(m.pose, start)
    truth = sim.camera.project(camera_frame_points(start[0], sim.scenario.target, camera_height()))
    np.testing.assert_array_equal(m.s[0], truth)
    np.testing.assert_array_equal(m.depth[0], np.full(4, sim.depth_star))


def test_windowed_rendering_and_cropped_extraction_see_what_the_full_image_sees():
    """The default rendered path (marker window, cropped extraction) against the full
    render and full-image extraction, over a rollout from random starts."""

    def rollout(**options):
        sim = make_sim("random", "rendered", 4, batch_size=2, **SMALL, **options)
        try:
            return _rollout(sim, steps=10)
        finally:
            sim.close()

    assert _equal(rollout(), rollout(render_window="full", extractor_crop=False))


def test_analytic_features_follow_the_kinematic_model_and_never_load_pybullet():
    """An analytic simulator built from a bare ``SimConfig`` (``motion`` follows the feature
    mode: ``test_sim_config``) opens no PyBullet client (checked in a fresh interpreter)."""
    import subprocess

    code = ("import sys; from vbc_trl.sim.sim_config import SimConfig; "
            "from vbc_trl.sim.simulator import ServoSimulator; "
            "sim = ServoSimulator(SimConfig(features='analytic')); sim.reset(); "
            "sim.step([[0.1, 0.0, 0.0]]); print('pybullet' in sys.modules, 'cv2' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_make_sim_takes_dynamics_words_and_rejects_unknown_options():
    assert make_sim("paper", "analytic", dynamics="off").config.dynamics == DynamicsConfig.ideal()
    assert make_sim("paper", "analytic", dynamics=True).config.dynamics == DynamicsConfig()
    with pytest.raises(OptionError, match="dynamics='maybe' is not allowed: choose one of on, off"):
        make_sim("paper", "analytic", dynamics="maybe")
    with pytest.raises(OptionError, match="unknown simulator option.*gain"):
        make_sim("paper", "analytic", gain=0.5)


def test_batch_size_is_checked():
    with pytest.raises(OptionError, match="batch_size=0 is not allowed"):
        ServoSimulator(SimConfig(features="analytic"), batch_size=0)


def test_a_depth_noise_below_zero_loses_the_target_instead_of_raising():
    """Depth noise of 1 m on a ceiling ~1.9 m away: a cycle whose noisy depth of some marker
    is not > 0 ends lost (the servo law needs every depth > 0); every cycle not lost has
    positive depths. The first cycle with a depth <= 0 is where it ends."""
    dynamics = dict(DynamicsConfig.ideal().__dict__, depth_noise_std=1.0)
    sim = make_sim("paper", "analytic", seed=3, dynamics=dynamics, **SMALL)
    measurements = [sim.reset()]
    while not measurements[-1].lost[0] and len(measurements) < 200:
        measurements.append(sim.step(np.zeros((1, 3))))
    *before, last = measurements
    assert last.lost[0] and last.found.all() and (last.depth <= 0).any()
    assert all((m.depth > 0).all() and not m.lost[0] for m in before)


def test_swapped_marker_colours_in_the_rendered_scene_lose_the_target():
    """Two marker discs repainted in each other's colour: the rendered simulator's image no
    longer orders its markers as the goal image does, so every marker is lost at once (no
    relabelled features reach the controller); repainted back, all are found again."""
    import pybullet

    from vbc_trl.sim.target import MARKER_COLOURS

    sim = make_sim("paper", "rendered", seed=0, **SMALL)
    scene = sim.scenes[0]

    def paint(body, colour):
        pybullet.changeVisualShape(scene.marker_bodies[body], -1, rgbaColor=[*colour, 1.0],
                                   physicsClientId=scene.client)

    try:
        assert not sim.reset().lost[0]
        paint(1, MARKER_COLOURS[2])
        paint(2, MARKER_COLOURS[1])
        m = sim.step(np.zeros((1, 3)))
        assert m.lost[0] and not m.found.any()
        paint(1, MARKER_COLOURS[1])
        paint(2, MARKER_COLOURS[2])
        assert sim.reset().found.all()
    finally:
        sim.close()
