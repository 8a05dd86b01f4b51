"""The PyBullet scene: rendered centroids against the pinhole model and the principal-point
convention, rendered depth, windowed rendering, and independent clients.

``python tests/sim/test_scene.py`` prints the measured numbers quoted in ``docs/geometry.md``.
"""

import math

import numpy as np
import pytest

from vbc_trl import load_scenario
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import PyBulletScene
from vbc_trl.sim.target import MARKER_COLOURS, camera_frame_points

SCENARIO = load_scenario("paper")
TARGET = SCENARIO.target
EXTRACTOR = ContourExtractor(MARKER_COLOURS)


def random_visible_poses(camera, n, seed=0, margin_px=None):
    """``n`` random poses around the target (yaw in [-180, 180) deg) from which every marker
    disc lies well inside the image."""
    k = camera.intrinsics()
    depth = TARGET.ceiling_height - camera_height()
    margin = 2 * TARGET.marker_radius * k.fx / depth if margin_px is None else margin_px
    rng = np.random.default_rng(seed)
    centre = TARGET.markers_xy.mean(axis=0)
    poses = []
    while len(poses) < n:
        pose = np.array([*rng.uniform(centre - 0.45, centre + 0.45), rng.uniform(-np.pi, np.pi)])
        s = k.project(camera_frame_points(pose, TARGET, camera_height()))
        if k.contains(s, margin=margin).all():
            poses.append(pose)
    return np.array(poses)


def centroid_offsets(width, height, n=40, seed=0, window="full"):
    """Rendered centroid minus our pinhole projection, ``(n, N, 2)`` px, and rendered depths."""
    camera = CameraModel(width=width, height=height)
    k = camera.intrinsics()
    scene = PyBulletScene(TARGET, camera, window=window)
    try:
        offsets, depths = [], []
        for pose in random_visible_poses(camera, n, seed):
            f = EXTRACTOR.extract(*scene.render(pose))
            assert f.found.all(), f"markers lost at pose {pose}"
            offsets.append(f.s - k.project(camera_frame_points(pose, TARGET, camera_height())))
            depths.append(f.depth)
        return np.array(offsets), np.array(depths), k
    finally:
        scene.close()


@pytest.mark.parametrize(("width", "height"), [(160, 120), (320, 240)])
def test_rendered_centroids_match_the_projection(width, height):
    offsets, depths, k = centroid_offsets(width, height)
    distance = np.linalg.norm(offsets, axis=-1)
    assert distance.mean() < 0.5
    assert distance.max() < 1.0
    # the principal point: our convention has no bias, the naive (W - 1) / 2, (H - 1) / 2 has
    # half a pixel on each axis
    bias_ours = offsets.reshape(-1, 2).mean(axis=0)
    naive_shift = np.array([k.cx - (width - 1) / 2, k.cy - (height - 1) / 2])
    bias_naive = bias_ours + naive_shift
    assert np.linalg.norm(bias_ours) < 0.1
    assert np.linalg.norm(bias_naive) > 0.5
    # rendered depth at the markers: ceiling height minus camera height
    np.testing.assert_allclose(depths, TARGET.ceiling_height - camera_height(), atol=0.01)


@pytest.mark.parametrize("window", ["target", "markers"])
def test_windowed_render_centroids_match_the_projection(window):
    offsets, depths, _ = centroid_offsets(320, 240, n=20, seed=3, window=window)
    distance = np.linalg.norm(offsets, axis=-1)
    assert distance.mean() < 0.5
    assert distance.max() < 1.0
    assert np.linalg.norm(offsets.reshape(-1, 2).mean(axis=0)) < 0.1
    np.testing.assert_allclose(depths, TARGET.ceiling_height - camera_height(), atol=0.01)


def _poses_in_and_out_of_view(camera, n, seed):
    """Random poses from the target being well inside the image to it being outside."""
    rng = np.random.default_rng(seed)
    centre = TARGET.markers_xy.mean(axis=0)
    return [
        np.array([*rng.uniform(centre - 1.0, centre + 1.0), rng.uniform(-np.pi, np.pi)])
        for _ in range(n)
    ]


@pytest.mark.parametrize(("width", "height"), [(160, 120), (320, 240)])
def test_windowed_render_matches_the_full_render(width, height):
    """``window='target'`` gives the full image (up to a rare edge pixel); ``window='markers'``
    the same features, over poses from fully visible to the target out of view."""
    camera = CameraModel(width=width, height=height)
    scenes = {w: PyBulletScene(TARGET, camera, window=w) for w in ("full", "target", "markers")}
    found = 0
    try:
        for pose in _poses_in_and_out_of_view(camera, 25, seed=7):
            full_rgb, full_depth = scenes["full"].render(pose)
            rgb, depth = scenes["target"].render(pose)
            differs = (rgb != full_rgb).any(-1)
            assert differs.sum() <= 2, (pose, int(differs.sum()))
            np.testing.assert_allclose(depth[~differs], full_depth[~differs], atol=1e-4)
            f = EXTRACTOR.extract(full_rgb, full_depth)
            for name in ("target", "markers"):
                g = EXTRACTOR.extract(*scenes[name].render(pose))
                np.testing.assert_array_equal(g.found, f.found)
                np.testing.assert_allclose(g.s, f.s, atol=0.05)
                np.testing.assert_allclose(g.depth, f.depth, atol=1e-3)
            found += int(f.found.sum())
    finally:
        for scene in scenes.values():
            scene.close()
    assert 0 < found < 25 * TARGET.num_markers  # some markers seen, some lost


def test_scene_without_board_sees_the_markers_on_the_background():
    """``board=False``: no board pixels; the same markers found, centroids within 0.15 px of
    the board scene's and as close to the projection."""
    camera = CameraModel(width=160, height=120)
    k = camera.intrinsics()
    with_board = PyBulletScene(TARGET, camera)
    scenes = [PyBulletScene(TARGET, camera, board=False, window=w) for w in ("full", "markers")]
    try:
        assert with_board.board_body is not None and scenes[0].board_body is None
        offsets = []
        for pose in random_visible_poses(camera, 15, seed=8):
            f = EXTRACTOR.extract(*with_board.render(pose))
            truth = k.project(camera_frame_points(pose, TARGET, camera_height()))
            for scene in scenes:
                rgb, depth = scene.render(pose)
                colours = {tuple(c) for c in np.unique(rgb.reshape(-1, 3), axis=0)}
                assert colours <= {
                    (255, 255, 255),
                    *(tuple(c) for c in (MARKER_COLOURS * 255).astype(int)),
                }
                g = EXTRACTOR.extract(rgb, depth)
                np.testing.assert_array_equal(g.found, f.found)
                np.testing.assert_allclose(g.s, f.s, atol=0.15)
                offsets.append(g.s - truth)
        distance = np.linalg.norm(offsets, axis=-1)
        assert distance.mean() < 0.5 and distance.max() < 1.0
    finally:
        with_board.close()
        for scene in scenes:
            scene.close()


def test_unknown_render_window_is_rejected():
    with pytest.raises(ValueError, match="window='roi' is not allowed"):
        PyBulletScene(TARGET, CameraModel(width=160, height=120), window="roi")


def test_two_scenes_are_independent():
    camera = CameraModel(width=160, height=120)
    a, b = PyBulletScene(TARGET, camera), PyBulletScene(TARGET, camera)
    try:
        assert a.client != b.client
        a.reset(np.array([0.1, 0.2, 0.0]))
        b.reset(np.array([0.3, 0.4, 0.5]))
        image_b = b.render()[0].copy()
        for _ in range(5):
            a.apply_twist(np.array([0.3, -0.2, 0.4]))
        assert np.abs(a.pose() - [0.1, 0.2, 0.0]).max() > 0.05
        np.testing.assert_array_equal(b.pose(), [0.3, 0.4, 0.5])
        np.testing.assert_array_equal(b.render()[0], image_b)
        a.close()
        np.testing.assert_array_equal(b.pose(), [0.3, 0.4, 0.5])  # closing a leaves b alive
    finally:
        a.close()
        b.close()


def _report() -> None:
    """Print the numbers of docs/geometry.md."""
    for w, h in ((160, 120), (320, 240), (640, 480)):
        k = CameraModel(width=w, height=h).intrinsics()
        offsets, depths, _ = centroid_offsets(w, h)
        bias = offsets.reshape(-1, 2).mean(axis=0)
        naive = bias + [k.cx - (w - 1) / 2, k.cy - (h - 1) / 2]
        dist = np.linalg.norm(offsets, axis=-1)
        print(
            f"{w}x{h}: fx={k.fx:.4f} fy={k.fy:.4f} cx={k.cx} cy={k.cy}; over 40 random poses "
            f"|centroid - projection| mean {dist.mean():.3f} px, max {dist.max():.3f} px; "
            f"mean bias ours ({bias[0]:+.4f}, {bias[1]:+.4f}) px, naive ((W-1)/2, (H-1)/2) "
            f"({naive[0]:+.4f}, {naive[1]:+.4f}) px = {np.linalg.norm(naive):.3f} px; "
            f"rendered depth {depths.min():.4f}..{depths.max():.4f} m"
        )
    k = CameraModel().intrinsics()
    depth = TARGET.ceiling_height - camera_height()
    radius = TARGET.marker_radius * k.fx / depth
    print(f"320x240 marker radius {radius:.2f} px at depth {depth} m")
    for name, pose in (("start", SCENARIO.start_low), ("goal", SCENARIO.goal)):
        s = k.project(camera_frame_points(pose, TARGET, camera_height()))
        border = np.minimum.reduce(
            [s[:, 0] + 0.5, k.width - 0.5 - s[:, 0], s[:, 1] + 0.5, k.height - 0.5 - s[:, 1]]
        )
        print(
            f"{name} (x={pose[0]} m, y={pose[1]} m, yaw={math.degrees(pose[2]):.2f} deg): "
            + "; ".join(
                f"{c} ({u:.1f}, {v:.1f}) px, {d:.1f} px from the border"
                for c, (u, v), d in zip(("red", "green", "blue", "yellow"), s, border, strict=True)
            )
        )


if __name__ == "__main__":
    _report()
