"""Motion models: the numpy kinematic twin follows PyBullet's joints, and both models move a
batch through the same interface."""

import numpy as np

from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.motion import KinematicMotion, PyBulletMotion, integrate_twist
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.scene import PyBulletScene

TARGET = load_scenario("paper").target


def test_kinematic_twin_follows_pybullet_under_reachable_twists():
    """Random twists whose change per cycle stays within the motors' force budget (as the
    default acceleration limits guarantee): the numpy twin matches to 1e-6."""
    scene = PyBulletScene(TARGET, CameraModel(width=160, height=120), substeps=4)
    try:
        rng = np.random.default_rng(1)
        start = np.array([0.1, 0.2, 0.3])
        scene.reset(start)
        twin = start[None].copy()
        twist = np.zeros(3)
        limit = np.array([0.8, 0.8, 1.0])
        for _ in range(100):
            twist = np.clip(twist + rng.uniform(-1, 1, 3) * [0.1, 0.1, 0.2], -limit, limit)
            pose = scene.apply_twist(twist)
            twin = integrate_twist(twin, twist[None], scene.control_period, scene.substeps)
            np.testing.assert_allclose(pose[:2], twin[0, :2], atol=1e-6, rtol=0)
            np.testing.assert_allclose(pose[2], twin[0, 2], atol=1e-6, rtol=0)
        assert np.abs(pose - start).max() > 0.1  # it did move
    finally:
        scene.close()


def test_kinematic_twin_follows_pybullet_under_arbitrary_twists_with_strong_motors():
    """Independent uniform twists each cycle. With the default force limits (500 N on a 20 kg
    base, 4 substeps of 25 ms) a jump of more than ~0.6 m/s is not reached within one
    substep, so this runs with strong motors."""
    scene = PyBulletScene(
        TARGET, CameraModel(width=160, height=120), substeps=4, max_force=1e6, max_torque=1e6
    )
    try:
        rng = np.random.default_rng(2)
        start = np.array([-0.1, 0.4, -2.0])
        scene.reset(start)
        twin = start[None].copy()
        for _ in range(100):
            twist = rng.uniform([-0.8, -0.8, -1.0], [0.8, 0.8, 1.0])
            pose = scene.apply_twist(twist)
            twin = integrate_twist(twin, twist[None], scene.control_period, scene.substeps)
            np.testing.assert_allclose(pose, twin[0], atol=1e-6, rtol=0)
    finally:
        scene.close()



def test_both_models_move_a_batch_alike():
    """The same poses and twists through ``KinematicMotion`` and ``PyBulletMotion``."""
    camera = CameraModel(width=160, height=120)
    poses = np.array([[0.1, 0.2, 0.3], [0.3, 0.1, -1.0]])
    twists = np.array([[0.05, -0.02, 0.1], [-0.04, 0.03, -0.2]])
    kinematic = KinematicMotion(2, 0.1, 4, TARGET, 0.25)
    bullet = PyBulletMotion([PyBulletScene(TARGET, camera) for _ in range(2)], TARGET, 0.25)
    try:
        bullet.place(np.arange(2), poses)
        kinematic.place(np.arange(2), poses)
        c = poses
        for _ in range(5):
            a, b = kinematic.advance(twists), bullet.advance(twists)
            c = integrate_twist(c, twists, 0.1, 4)
        np.testing.assert_array_equal(a, c)
        np.testing.assert_allclose(a, b, atol=1e-6)
        np.testing.assert_allclose(kinematic.camera_points([1]), bullet.camera_points([1]), atol=1e-6)
        assert np.abs(a - poses).max() > 0.01
    finally:
        bullet.close()
