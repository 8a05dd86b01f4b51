"""Rigid motions: theta-u round trips (near 0 and pi too), the exponential map against a
matrix exponential computed another way, and inverses."""

import numpy as np
import pytest
from scipy.linalg import expm

from vbc_trl.sim.se3 import (
    exp_twist,
    homogeneous,
    inverse,
    pose_vector,
    rotation_from_thetau,
    skew,
    thetau_from_rotation,
)

RNG = np.random.default_rng(0)


def _random_thetau(n, low=0.0, high=np.pi):
    axis = RNG.standard_normal((n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis * RNG.uniform(low, high, (n, 1))


@pytest.mark.parametrize(("low", "high"), [(0.0, 1e-9), (1e-6, 1e-3), (0.1, 3.0), (np.pi - 1e-3, np.pi - 1e-9)])
def test_thetau_round_trip(low, high):
    u = _random_thetau(200, low, high)
    R = rotation_from_thetau(u)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(thetau_from_rotation(R), u, atol=1e-7 if high > 3 else 1e-12)
    np.testing.assert_allclose(R, np.array([expm(skew(v)) for v in u]), atol=1e-12)


def test_exp_twist_is_the_matrix_exponential_of_the_twist():
    for v in RNG.normal(size=(50, 6)):
        xi = np.zeros((4, 4))
        xi[:3, :3] = skew(v[3:])
        xi[:3, 3] = v[:3]
        np.testing.assert_allclose(exp_twist(v, 0.04), expm(xi * 0.04), atol=1e-13)
    np.testing.assert_allclose(exp_twist(np.array([1.0, 2.0, 3.0, 0, 0, 0]), 0.5)[:3, 3], [0.5, 1.0, 1.5])


def test_pose_vectors_and_inverses():
    poses = np.concatenate([RNG.normal(size=(20, 3)), _random_thetau(20, 0.0, 3.0)], -1)
    M = homogeneous(poses)
    np.testing.assert_allclose(pose_vector(M), poses, atol=1e-10)
    np.testing.assert_allclose(M @ inverse(M), np.broadcast_to(np.eye(4), M.shape), atol=1e-12)
