"""Lost markers: both extractors lose a marker that leaves the image, at the same place, and
the contour extractor loses a marker that is missing from the image, has no usable depth, is
duplicated or swapped with another; a malformed image is one ``ImageError``. The cheaper rendered
paths (``ContourExtractor(crop=True)``, ``PyBulletScene(window=...)``) lose the same markers
at the same poses as the baseline, with the same centroids."""

import cv2
import numpy as np
import pybullet
import pytest

from vbc_trl import load_scenario
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor, ImageError, blob_pixels, lose_relabelled
from vbc_trl.sim.features import AnalyticProjector, Features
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


# -- faults: depth, image format, ambiguous markers ------------------------------------------
CENTRES = np.array([[40.0, 30.0], [110.0, 30.0], [110.0, 90.0], [40.0, 90.0]])  # (u, v) px


def _discs(centres=CENTRES, colours=MARKER_COLOURS, radius=8, size=(160, 120), depth=2.0):
    """A grey image with a disc per marker drawn by OpenCV (not the renderer), and a flat depth."""
    w, h = size
    rgb = np.full((h, w, 3), 230, dtype=np.uint8)
    for (u, v), colour in zip(centres, colours, strict=True):
        cv2.circle(rgb, (int(u), int(v)), radius, tuple(int(c) for c in np.asarray(colour) * 255), -1)
    return rgb, np.full((h, w), depth)


def _marker_pixels(rgb, i):
    return np.all(rgb == (MARKER_COLOURS[i] * 255).astype(np.uint8), axis=-1)


def test_synthetic_discs_give_their_centres_and_depth():
    rgb, depth = _discs()
    for extractor in (ContourExtractor(MARKER_COLOURS), ContourExtractor(MARKER_COLOURS, crop=True)):
        f = extractor.extract(rgb, depth)
        assert f.found.all()
        np.testing.assert_allclose(f.s, CENTRES, atol=1e-9)  # a filled circle is symmetric
        np.testing.assert_array_equal(f.depth, 2.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 0.0, -1.5])
def test_a_marker_without_usable_depth_is_lost(bad):
    rgb, depth = _discs()
    depth[_marker_pixels(rgb, 1)] = bad
    f = ContourExtractor(MARKER_COLOURS).extract(rgb, depth)
    np.testing.assert_array_equal(f.found, [True, False, True, True])
    assert np.isnan(f.s[1]).all() and np.isnan(f.depth[1])


def test_a_marker_depth_is_the_median_of_its_usable_pixels():
    """Holes in the depth map (NaN, 0) leave the marker found, its depth the median of the
    other pixels; with fewer than min_area usable pixels it is lost."""
    rgb, depth = _discs()
    rng = np.random.default_rng(0)
    pixels = np.argwhere(_marker_pixels(rgb, 2))
    depth[tuple(pixels.T)] = rng.uniform(1.0, 3.0, len(pixels))
    holes = pixels[rng.permutation(len(pixels))[: len(pixels) // 2]]
    depth[tuple(holes[::2].T)] = np.nan
    depth[tuple(holes[1::2].T)] = 0.0
    usable = depth[tuple(pixels.T)]
    usable = usable[np.isfinite(usable) & (usable > 0)]
    f = ContourExtractor(MARKER_COLOURS).extract(rgb, depth)
    assert f.found.all()
    assert f.depth[2] == np.median(usable)
    depth[tuple(pixels[3:].T)] = np.nan  # 3 usable pixels left, under min_area=4
    assert not ContourExtractor(MARKER_COLOURS).extract(rgb, depth).found[2]


def test_a_float_image_in_unit_range_is_refused_not_lost():
    rgb, depth = _discs()
    with pytest.raises(ImageError, match=r"dtype float32: expected uint8 .*\* 255"):
        ContourExtractor(MARKER_COLOURS).extract(rgb.astype(np.float32) / 255, depth)


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (lambda rgb, d: (rgb[..., 0], d), r"shape \(120, 160\): expected \(H, W, 3\)"),
        (lambda rgb, d: (rgb[..., :2], d), r"shape \(120, 160, 2\)"),
        (lambda rgb, d: (rgb, d[:60]), r"depth map of shape \(60, 160\): expected \(120, 160\)"),
        (lambda rgb, d: (rgb, d.T), r"depth map of shape \(160, 120\)"),
        (lambda rgb, d: (rgb, d.astype(np.uint16)), "depth map of dtype uint16"),
        (lambda rgb, d: (rgb.astype(np.int64), d), "dtype int64: expected uint8"),
    ],
)
def test_a_malformed_image_raises_one_image_error(image, message):
    with pytest.raises(ImageError, match=message) as info:
        ContourExtractor(MARKER_COLOURS).extract(*image(*_discs()))
    assert "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_an_rgba_image_gives_the_features_of_its_rgb():
    rgb, depth = _discs()
    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    for crop in (False, True):
        extractor = ContourExtractor(MARKER_COLOURS, crop=crop)
        f, g = extractor.extract(rgba, depth), extractor.extract(rgb, depth)
        np.testing.assert_array_equal(f.s, g.s)
        np.testing.assert_array_equal(f.found, g.found)


def test_a_duplicated_marker_colour_is_lost_not_relabelled():
    """A second red disc: red is ambiguous and lost, whichever disc is larger; the other
    markers stay found. A speck under min_area does not make it ambiguous."""
    for radius in (5, 8, 11):
        rgb, depth = _discs()
        cv2.circle(rgb, (75, 60), radius, (255, 0, 0), -1)
        f = ContourExtractor(MARKER_COLOURS).extract(rgb, depth)
        np.testing.assert_array_equal(f.found, [False, True, True, True])
    rgb, depth = _discs()
    rgb[60, 75] = (255, 0, 0)
    f = ContourExtractor(MARKER_COLOURS).extract(rgb, depth)
    assert f.found.all()
    np.testing.assert_allclose(f.s[0], CENTRES[0], atol=1e-9)


def test_colours_a_pixel_could_match_twice_are_refused():
    """Red and yellow differ by 255 in green only: allowed up to tolerance 127 (no green level
    lies within 127 of both 0 and 255), refused from 128 (level 127 or 128 lies within both)."""
    red_yellow = MARKER_COLOURS[[0, 3]]
    ContourExtractor(red_yellow, tolerance=127)
    with pytest.raises(ValueError, match="marker colours 0 and 1 are not allowed together with tolerance=128"):
        ContourExtractor(red_yellow, tolerance=128)


@pytest.mark.parametrize("order", [[1, 0, 2, 3], [0, 1, 3, 2], [2, 1, 0, 3], [0, 3, 2, 1], [3, 2, 1, 0]])
def test_swapped_marker_colours_lose_every_marker(order):
    """Swapping two colours (or reversing the order) turns a triple of markers over against
    the reference image: all are lost, none relabelled."""
    reference = ContourExtractor(MARKER_COLOURS).extract(*_discs()).s
    f = ContourExtractor(MARKER_COLOURS).extract(*_discs(colours=MARKER_COLOURS[order]))
    assert f.found.all()
    g = lose_relabelled(f, reference)
    assert not g.found.any() and np.isnan(g.s).all() and np.isnan(g.depth).all()


def test_a_moved_camera_keeps_the_marker_order():
    """Rotated, shifted, scaled and seen in perspective, the right colours stay found; with
    one marker lost the other three are still checked."""
    reference = ContourExtractor(MARKER_COLOURS).extract(*_discs()).s
    angle = np.radians(150.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    centre = CENTRES.mean(axis=0)
    moved = (CENTRES - centre) @ rotation.T * 0.6 + centre + [5.0, -3.0]
    homography = np.array([[1.0, 0.1, 0.0], [0.05, 0.9, 0.0], [1e-3, 5e-4, 1.0]])
    seen = np.c_[moved, np.ones(4)] @ homography.T
    seen = seen[:, :2] / seen[:, 2:]
    f = ContourExtractor(MARKER_COLOURS).extract(*_discs(centres=seen, radius=5))
    assert lose_relabelled(f, reference).found.all()
    f.found[1], f.s[1] = False, np.nan
    swapped = f.s.copy()
    swapped[[0, 2]] = swapped[[2, 0]]
    np.testing.assert_array_equal(lose_relabelled(f, reference).found, f.found)
    assert not lose_relabelled(Features(swapped, f.depth, f.found), reference).found.any()


def test_rendered_marker_with_corrupt_depth_or_swapped_colour(scene):
    """On a PyBullet image: NaN depth on a marker's pixels loses it; two marker bodies painted
    in each other's colour lose every marker against the unswapped image."""
    pose = np.array([*TARGET.markers_xy.mean(axis=0), 0.3])
    extractor = ContourExtractor(MARKER_COLOURS)
    rgb, depth = scene.render(pose)
    reference = extractor.extract(rgb, depth)
    assert reference.found.all()
    corrupt = depth.copy()
    corrupt[_marker_pixels(rgb, 3)] = np.nan
    np.testing.assert_array_equal(extractor.extract(rgb, corrupt).found, [True, True, True, False])

    def paint(body, colour):
        pybullet.changeVisualShape(scene.marker_bodies[body], -1, rgbaColor=[*colour, 1.0],
                                   physicsClientId=scene.client)

    paint(0, MARKER_COLOURS[1])
    paint(1, MARKER_COLOURS[0])
    try:
        swapped = extractor.extract(*scene.render(pose))
        assert swapped.found.all()
        np.testing.assert_allclose(swapped.s[[1, 0]], reference.s[[0, 1]], atol=1e-9)
        assert not lose_relabelled(swapped, reference.s).found.any()
    finally:
        paint(0, MARKER_COLOURS[0])
        paint(1, MARKER_COLOURS[1])
    assert lose_relabelled(extractor.extract(*scene.render(pose)), reference.s).found.all()


def test_blob_pixels_counts_the_filled_contour():
    """Pick's theorem against the pixels OpenCV fills inside each outer contour, on random
    blobs (holes, pinches, lines, single pixels)."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        mask = (rng.random((12, 12)) < rng.uniform(0.2, 0.8)).astype(np.uint8) * 255
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        for c in contours:
            filled = int((cv2.drawContours(np.zeros_like(mask), [c], -1, 255, -1) > 0).sum())
            assert abs(blob_pixels(c) - filled) <= 0.5
