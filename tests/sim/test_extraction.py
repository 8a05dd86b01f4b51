"""Lost markers: both extractors lose a marker that leaves the image, at the same place, and
the contour extractor loses a marker that is missing from the image. The cheaper rendered
paths (``ContourExtractor(crop=True)``, ``PyBulletScene(window=...)``) lose the same markers
at the same poses as the baseline, with the same centroids."""

import numpy as np
import pybullet
import pytest

from vbc_trl import load_scenario
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor
from vbc_trl.sim.features import AnalyticProjector
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import PyBulletScene
from vbc_trl.sim.target import MARKER_COLOURS, camera_frame_points

TARGET = load_scenario("paper").target
DEPTH = TARGET.ceiling_height - camera_height()
CAMERA_MODEL = CameraModel(width=160, height=120)
K = CAMERA_MODEL.intrinsics()
RADIUS_PX = TARGET.marker_radius * K.fx / DEPTH


@pytest.fixture(scope="module")
def scene():
    scene = PyBulletScene(TARGET, CAMERA_MODEL)
    yield scene
    scene.close()


@pytest.fixture(scope="module")
def windowed_scenes():
    """The cheaper scenes, each with how far its centroids may be from the baseline's (px):
    without the board the discs keep a few rim pixels that the board takes."""
    scenes = {
        "target": (PyBulletScene(TARGET, CAMERA_MODEL, window="target"), 0.05),
        "markers": (PyBulletScene(TARGET, CAMERA_MODEL, window="markers"), 0.05),
        "no board": (PyBulletScene(TARGET, CAMERA_MODEL, window="markers", board=False), 0.15),
    }
    yield scenes
    for s, _ in scenes.values():
        s.close()


def _border_distance(s):
    """Distance in px of each point to the nearest image edge (the edge of the outer pixels)."""
    u, v = s[..., 0], s[..., 1]
    return np.minimum.reduce([u + 0.5, K.width - 0.5 - u, v + 0.5, K.height - 0.5 - v])


def _sweep(direction, yaw_deg):
    """Poses that slide the target towards one border in 0.1 px steps, and the distance of
    the leading marker centre to the border."""
    centre = TARGET.markers_xy.mean(axis=0)
    direction = np.asarray(direction, dtype=np.float64)
    yaw = np.radians(yaw_deg)
    poses = [
        np.array([*(centre + t * direction), yaw]) for t in np.arange(0.0, 1.2, 0.1 * DEPTH / K.fx)
    ]
    lead = [
        _border_distance(K.project(camera_frame_points(p, TARGET, camera_height()))).min()
        for p in poses
    ]
    return poses, lead


SWEEPS = [((1, 0), 0.0), ((-1, 0), 0.0), ((0, 1), 0.0), ((0, -1), 0.0), ((0.6, 0.8), 25.0)]


def _both(scene, pose):
    points = camera_frame_points(pose, TARGET, camera_height())
    analytic = AnalyticProjector(K, marker_radius_m=TARGET.marker_radius).project(points)
    rendered = ContourExtractor(MARKER_COLOURS).extract(*scene.render(pose))
    return K.project(points), analytic, rendered


@pytest.mark.parametrize(("direction", "yaw_deg"), SWEEPS)
def test_marker_leaving_the_image_is_lost_in_both_extractors_at_the_same_place(
    scene, direction, yaw_deg
):
    """Slide the robot so that the target drifts towards one border, in 0.1 px steps around
    the point where the leading marker disc reaches the border."""
    poses, lead = _sweep(direction, yaw_deg)
    window = [p for p, d in zip(poses, lead, strict=True) if RADIUS_PX - 3 < d < RADIUS_PX + 4]
    assert len(window) > 40

    lost_at = {}
    for pose in window:
        s, analytic, rendered = _both(scene, pose)
        distance = _border_distance(s)
        for name, f in (("analytic", analytic), ("rendered", rendered)):
            if name not in lost_at and not f.found.all():
                lost_at[name] = distance.min()
                # only the markers at the border are lost; the others are still there
                assert f.found[distance > distance.min() + 3].all()
                assert np.isnan(f.s[~f.found]).all() and np.isnan(f.depth[~f.found]).all()
    assert set(lost_at) == {"analytic", "rendered"}, "a marker at the border was never lost"
    # the disc touches the border when its centre is one radius from it
    for name, d in lost_at.items():
        assert abs(d - RADIUS_PX) < 1.5, (name, d)
    assert abs(lost_at["analytic"] - lost_at["rendered"]) < 1.0

    # well inside, both see all four; the disc fully outside, both lose it
    _, analytic, rendered = _both(scene, window[0])
    assert analytic.found.all() and rendered.found.all()
    far = [p for p, d in zip(poses, lead, strict=True) if d < -2 * RADIUS_PX][:1]
    assert far, "the sweep never took a marker fully out"
    _, analytic, rendered = _both(scene, far[0])
    assert not analytic.found.all() and not rendered.found.all()


def test_marker_missing_from_the_image_is_lost(scene):
    pose = np.array([*TARGET.markers_xy.mean(axis=0), 0.3])
    extractor = ContourExtractor(MARKER_COLOURS)
    f = extractor.extract(*scene.render(pose))
    assert f.found.all()
    pybullet.changeVisualShape(
        scene.marker_bodies[2], -1, rgbaColor=[0, 0, 0, 0], physicsClientId=scene.client
    )
    try:
        g = extractor.extract(*scene.render(pose))
        np.testing.assert_array_equal(g.found, [True, True, False, True])
        assert np.isnan(g.s[2]).all() and np.isnan(g.depth[2])
        np.testing.assert_allclose(g.s[[0, 1, 3]], f.s[[0, 1, 3]], atol=1e-9)
        assert not g.all_found
    finally:
        pybullet.changeVisualShape(
            scene.marker_bodies[2],
            -1,
            rgbaColor=[*MARKER_COLOURS[2], 1.0],
            physicsClientId=scene.client,
        )
    assert extractor.extract(*scene.render(pose)).found.all()


def test_contour_extractor_ignores_specks():
    """A marker colour covering fewer pixels than ``min_area`` does not count."""
    rgb = np.full((120, 160, 3), 230, dtype=np.uint8)
    rgb[50:52, 70] = (255, 0, 0)  # 2 px of red
    rgb[20:30, 20:30] = (0, 255, 0)  # a 10x10 green block
    f = ContourExtractor(MARKER_COLOURS).extract(rgb, np.full((120, 160), 2.0))
    np.testing.assert_array_equal(f.found, [False, True, False, False])
    np.testing.assert_allclose(f.s[1], [24.5, 24.5])
    assert f.depth[1] == 2.0


@pytest.mark.parametrize(("direction", "yaw_deg"), SWEEPS)
def test_cropped_and_windowed_paths_lose_markers_where_the_baseline_does(
    scene, windowed_scenes, direction, yaw_deg
):
    """Over the same border sweeps, from all four markers seen to the leading one fully
    outside: the same ``found`` at every pose and the same centroids and depths."""
    poses, lead = _sweep(direction, yaw_deg)
    window = [p for p, d in zip(poses, lead, strict=True) if -2 * RADIUS_PX < d < RADIUS_PX + 4]
    baseline, cropped = (
        ContourExtractor(MARKER_COLOURS),
        ContourExtractor(MARKER_COLOURS, crop=True),
    )
    lost = 0
    for pose in window[::2]:
        image = scene.render(pose)
        f = baseline.extract(*image)
        lost += int(not f.found.all())
        g = cropped.extract(*image)
        np.testing.assert_array_equal(g.found, f.found)
        np.testing.assert_array_equal(g.s, f.s)
        np.testing.assert_array_equal(g.depth, f.depth)
        for name, (windowed, atol) in windowed_scenes.items():
            for extractor in (baseline, cropped):
                h = extractor.extract(*windowed.render(pose))
                np.testing.assert_array_equal(h.found, f.found, err_msg=f"{name} at {pose}")
                np.testing.assert_allclose(h.s, f.s, atol=atol, err_msg=name)
                np.testing.assert_allclose(h.depth, f.depth, atol=1e-3)
    assert 0 < lost < len(window[::2])  # the sweep crosses the loss point


def test_cropped_extractor_on_synthetic_images():
    """Specks, a marker touching the border, a marker alone and an empty image: the same as
    the full-image passes."""
    rgb = np.full((120, 160, 3), 230, dtype=np.uint8)
    rgb[:, :20] = 255  # white background next to the grey board
    rgb[50:52, 70] = (255, 0, 0)  # 2 px of red: a speck
    rgb[20:30, 20:30] = (0, 255, 0)  # a green block on the board
    rgb[0:6, 100:108] = (0, 0, 255)  # a blue block touching the top border
    rgb[110:119, 150:159] = (250, 250, 10)  # a yellow block one pixel from two borders
    depth = np.full((120, 160), 2.0)
    full, cropped = ContourExtractor(MARKER_COLOURS), ContourExtractor(MARKER_COLOURS, crop=True)
    f, g = full.extract(rgb, depth), cropped.extract(rgb, depth)
    np.testing.assert_array_equal(f.found, [False, True, False, True])
    np.testing.assert_array_equal(g.found, f.found)
    np.testing.assert_array_equal(g.s, f.s)
    np.testing.assert_allclose(g.s[1], [24.5, 24.5])
    np.testing.assert_allclose(g.s[3], [154.0, 114.0])
    # one marker alone: its crop is its own box plus a pixel
    lone = np.full_like(rgb, 230)
    lone[60:70, 80:90] = (255, 0, 0)
    np.testing.assert_array_equal(cropped.extract(lone, depth).s, full.extract(lone, depth).s)
    empty = cropped.extract(np.full_like(rgb, 230), depth)
    assert not empty.found.any() and np.isnan(empty.s).all()


def test_cropped_extractor_rejects_colours_it_cannot_crop_to():
    with pytest.raises(ValueError, match="crop=True is not allowed"):
        ContourExtractor([[1.0, 0.0, 0.0], [0.95, 0.95, 0.95]], crop=True)
    ContourExtractor([[1.0, 0.0, 0.0], [0.95, 0.95, 0.95]])  # without crop it is allowed
