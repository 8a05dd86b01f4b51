"""Rendering a window of the image: the off-axis projection gives the full image's pixels,
and the predicted window holds every pixel the target covers, checked on PyBullet renders."""

import numpy as np
import pytest
from test_scene import TARGET, _poses_in_and_out_of_view, random_visible_poses

from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.render_window import WINDOW_MARGIN_PX, image_window, window_projection_matrix
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import PyBulletScene


@pytest.mark.parametrize(("width", "height"), [(160, 120), (320, 240)])
def test_window_projection_renders_the_same_pixels_as_the_full_image(width, height):
    """A sub-window rendered with the off-axis matrix is the same pixel grid: its pixels equal
    the full image's, up to a rare pixel on a triangle edge (float rounding)."""
    camera = CameraModel(width=width, height=height)
    scene = PyBulletScene(TARGET, camera)
    rng = np.random.default_rng(4)
    projection = camera.projection_matrix()
    try:
        for pose in random_visible_poses(camera, 4, seed=5):
            rgb, depth = scene.draw(pose, width, height, projection)
            for _ in range(3):
                w, h = int(rng.integers(5, width)), int(rng.integers(5, height))
                j0, i0 = int(rng.integers(0, width - w + 1)), int(rng.integers(0, height - h + 1))
                window = (j0, i0, w, h)
                sub_projection = window_projection_matrix(projection, width, height, window)
                sub_rgb, sub_depth = scene.draw(pose, w, h, sub_projection)
                differs = (sub_rgb != rgb[i0 : i0 + h, j0 : j0 + w]).any(-1)
                assert differs.sum() <= 2, (pose, window, int(differs.sum()))
                same = ~differs
                np.testing.assert_allclose(  # metres; float32 rounding of the depth buffer
                    sub_depth[same], depth[i0 : i0 + h, j0 : j0 + w][same], atol=1e-4
                )
    finally:
        scene.close()


def test_image_window_holds_every_pixel_of_the_target():
    """Even without its safety margin, the predicted window holds every pixel that the board
    and markers (or the markers alone) cover, and is at most two pixels larger."""
    camera = CameraModel(width=160, height=120)
    k = camera.intrinsics()
    scene = PyBulletScene(TARGET, camera)
    seen = {"target": 0, "markers": 0, "none": 0, "tight": 0}
    try:
        for pose in _poses_in_and_out_of_view(camera, 60, seed=6):
            rgb, _ = scene.render(pose)
            covered = {
                "target": (rgb != 255).any(-1),  # anything but the white background
                "markers": (rgb < 100).any(-1),  # the marker colours each have a zero channel
            }
            for name, pixels in covered.items():
                board = name == "target"
                window = image_window(pose, TARGET, k, camera_height(), board=board, margin_px=0)
                if window is None:
                    assert not pixels.any()
                    seen["none"] += 1
                    continue
                j0, i0, w, h = window
                inside = np.zeros_like(pixels)
                inside[i0 : i0 + h, j0 : j0 + w] = True
                assert not (pixels & ~inside).any(), (name, pose)
                if not pixels.any():
                    continue
                seen[name] += 1
                if j0 > 0 and i0 > 0 and j0 + w < k.width and i0 + h < k.height:
                    # all of it in view: the window is tight
                    ii, jj = np.nonzero(pixels)
                    slack = [
                        jj.min() - j0,
                        ii.min() - i0,
                        j0 + w - 1 - jj.max(),
                        i0 + h - 1 - ii.max(),
                    ]
                    assert max(slack) <= 2, (name, pose, slack)
                    seen["tight"] += 1
                    padded = image_window(pose, TARGET, k, camera_height(), board=board)
                    m = WINDOW_MARGIN_PX
                    pj0, pi0 = max(j0 - m, 0), max(i0 - m, 0)
                    pj1, pi1 = min(j0 + w - 1 + m, k.width - 1), min(i0 + h - 1 + m, k.height - 1)
                    assert padded == (pj0, pi0, pj1 - pj0 + 1, pi1 - pi0 + 1)
    finally:
        scene.close()
    assert min(seen.values()) > 0, seen


