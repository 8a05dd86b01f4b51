"""The free camera's scene: rendered centroids against the projection of the points from
random camera poses, and the disc window giving the full image's features."""

import numpy as np

from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.camera_scene import CameraScene, disc_window
from vbc_trl.sim.extraction import ContourExtractor
from vbc_trl.sim.free_camera import points_in_camera
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.se3 import homogeneous
from vbc_trl.sim.target import MARKER_COLOURS

SCENARIO = load_scenario("visp_random")
CAMERA = CameraModel(width=640, height=480)


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([SCENARIO.sample_start(rng) for _ in range(n)])


def test_rendered_centroids_match_the_projection():
    k = CAMERA.intrinsics()
    full = CameraScene(SCENARIO.points, SCENARIO.marker_radius, CAMERA, window="full")
    windowed = CameraScene(SCENARIO.points, SCENARIO.marker_radius, CAMERA, window="markers")
    extractor = ContourExtractor(MARKER_COLOURS)
    seen = 0
    try:
        for pose in _poses(40):
            p = points_in_camera(homogeneous(pose), SCENARIO.points)
            truth = k.project(p)
            if not k.contains(truth, margin=20).all():
                continue
            f = extractor.extract(*full.render(pose))
            assert f.found.all()
            np.testing.assert_allclose(f.s, truth, atol=0.25)  # px, at 640x480
            np.testing.assert_allclose(f.depth, p[:, 2], rtol=0.02)
            g = extractor.extract(*windowed.render(pose))
            np.testing.assert_allclose(g.s, f.s, atol=1e-9)
            assert disc_window(SCENARIO.points, SCENARIO.marker_radius, homogeneous(pose), k) is not None
            seen += 1
    finally:
        full.close()
        windowed.close()
    assert seen >= 5
