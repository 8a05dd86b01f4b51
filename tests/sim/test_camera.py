"""The camera: its projection matrix is PyBullet's, float for float, over many settings; the
intrinsics derived from it; the image-size checks; projection and containment."""

import itertools
import math

import numpy as np
import pytest

from vbc_trl.sim.camera import CameraIntrinsics, CameraModel


@pytest.mark.parametrize("fov", [13.3, 30.0, 45.0, 45.7, 60.0, 90.0])
def test_projection_matrix_is_pybullets_float_for_float(fov):
    from vbc_trl.sim.scene import pybullet

    for (w, h), near, far in itertools.product(
        [(320, 240), (160, 120), (640, 480), (100, 37), (33, 1000)], [0.01, 0.05, 0.3], [2.0, 5.0, 100.0]
    ):
        model = CameraModel(width=w, height=h, fov_deg=fov, near=near, far=far)
        expected = pybullet.computeProjectionMatrixFOV(fov=fov, aspect=w / h, nearVal=near, farVal=far)
        assert tuple(model.projection_matrix()) == tuple(expected), (w, h, near, far)


@pytest.mark.parametrize(("width", "height"), [(31, 120), (160, 31)])
def test_tiny_camera_raises(width, height):
    name, value = ("width", 31) if width == 31 else ("height", 31)
    with pytest.raises(ValueError, match=rf"{name}={value}"):
        CameraIntrinsics(width, height, 100.0, 100.0, 15.0, 15.0)


def test_camera_intrinsics_from_pybullet_projection():
    """fx = fy = (H / 2) / tan(fov / 2) for a vertical field of view of 45 degrees."""
    for w, h in ((160, 120), (320, 240)):
        k = CameraModel(width=w, height=h).intrinsics()
        f = (h / 2) / math.tan(math.radians(45.0) / 2)
        assert k.fx == pytest.approx(f, rel=1e-6) and k.fy == pytest.approx(f, rel=1e-6)
        assert (k.cx, k.cy) == (w / 2, h / 2 - 1)


def test_projection_and_containment():
    k = CameraIntrinsics(160, 120, 100.0, 110.0, 80.0, 59.0)
    s = k.project(np.array([[0.1, -0.2, 2.0], [0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(s, [[100.0 * 0.05 + 80.0, 110.0 * -0.1 + 59.0], [80.0, 59.0]])
    inside = k.contains(np.array([[-0.5, -0.5], [159.5, 119.5], [-0.6, 10.0], [10.0, 119.6]]))
    assert inside.tolist() == [True, True, False, False]
    assert k.contains(np.array([[4.0, 60.0]]), margin=5.0).tolist() == [False]
    assert k.diagonal == pytest.approx(math.hypot(160, 120))


def test_depth_from_buffer_inverts_the_opengl_depth():
    model = CameraModel(near=0.05, far=5.0)
    z = np.array([0.05, 0.3, 2.0, 5.0])
    buffer = (1 / model.near - 1 / z) / (1 / model.near - 1 / model.far)  # OpenGL's [0, 1] depth
    np.testing.assert_allclose(model.depth_from_buffer(buffer), z, rtol=1e-12)
