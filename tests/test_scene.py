"""The PyBullet scene: mounting height, rendered centroids against the pinhole model and the
principal-point convention, rendered depth, the kinematic twin, and independent clients.

``python tests/test_scene.py`` prints the measured numbers quoted in ``docs/geometry.md``.
"""

import math

import numpy as np
import pybullet
import pytest

from vbc_trl import load_scenario
from vbc_trl.features import ContourExtractor
from vbc_trl.scene import (
    MARKER_COLOURS,
    WINDOW_MARGIN_PX,
    CameraModel,
    PyBulletScene,
    camera_frame_points,
    image_window,
    window_projection_matrix,
)
from vbc_trl.simulator import CAMERA_HEIGHT, integrate_twist

SCENARIO = load_scenario("paper")
TARGET = SCENARIO.target
EXTRACTOR = ContourExtractor(MARKER_COLOURS)


def random_visible_poses(camera, n, seed=0, margin_px=None):
    """``n`` random poses around the target (yaw in [-180, 180) deg) from which every marker
    disc lies well inside the image."""
    k = camera.intrinsics()
    depth = TARGET.ceiling_height - CAMERA_HEIGHT
    margin = 2 * TARGET.marker_radius * k.fx / depth if margin_px is None else margin_px
    rng = np.random.default_rng(seed)
    centre = TARGET.markers_xy.mean(axis=0)
    poses = []
    while len(poses) < n:
        pose = np.array([*rng.uniform(centre - 0.45, centre + 0.45), rng.uniform(-np.pi, np.pi)])
        s = k.project(camera_frame_points(pose, TARGET, CAMERA_HEIGHT))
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
            offsets.append(f.s - k.project(camera_frame_points(pose, TARGET, CAMERA_HEIGHT)))
            depths.append(f.depth)
        return np.array(offsets), np.array(depths), k
    finally:
        scene.close()


def test_camera_height_from_forward_kinematics():
    scene = PyBulletScene(TARGET, CameraModel(width=160, height=120))
    try:
        for pose in ([0.0, 0.0, 0.0], [0.3, -0.2, 1.2]):
            scene.reset(np.array(pose))
            state = pybullet.getLinkState(
                scene.robot, 3, computeForwardKinematics=True, physicsClientId=scene.client
            )
            assert state[4][2] == pytest.approx(CAMERA_HEIGHT, abs=1e-9)
            # the camera sits on the yaw axis, at the robot's (x, y)
            np.testing.assert_allclose(state[4][:2], pose[:2], atol=1e-9)
        assert scene.camera_height == pytest.approx(CAMERA_HEIGHT, abs=1e-9)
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
    np.testing.assert_allclose(depths, TARGET.ceiling_height - CAMERA_HEIGHT, atol=0.01)


@pytest.mark.parametrize("window", ["target", "markers"])
def test_windowed_render_centroids_match_the_projection(window):
    offsets, depths, _ = centroid_offsets(320, 240, n=20, seed=3, window=window)
    distance = np.linalg.norm(offsets, axis=-1)
    assert distance.mean() < 0.5
    assert distance.max() < 1.0
    assert np.linalg.norm(offsets.reshape(-1, 2).mean(axis=0)) < 0.1
    np.testing.assert_allclose(depths, TARGET.ceiling_height - CAMERA_HEIGHT, atol=0.01)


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


def _poses_in_and_out_of_view(camera, n, seed):
    """Random poses from the target being well inside the image to it being outside."""
    rng = np.random.default_rng(seed)
    centre = TARGET.markers_xy.mean(axis=0)
    return [
        np.array([*rng.uniform(centre - 1.0, centre + 1.0), rng.uniform(-np.pi, np.pi)])
        for _ in range(n)
    ]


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
                window = image_window(pose, TARGET, k, CAMERA_HEIGHT, board=board, margin_px=0)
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
                    padded = image_window(pose, TARGET, k, CAMERA_HEIGHT, board=board)
                    m = WINDOW_MARGIN_PX
                    pj0, pi0 = max(j0 - m, 0), max(i0 - m, 0)
                    pj1, pi1 = min(j0 + w - 1 + m, k.width - 1), min(i0 + h - 1 + m, k.height - 1)
                    assert padded == (pj0, pi0, pj1 - pj0 + 1, pi1 - pi0 + 1)
    finally:
        scene.close()
    assert min(seen.values()) > 0, seen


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
            truth = k.project(camera_frame_points(pose, TARGET, CAMERA_HEIGHT))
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
    depth = TARGET.ceiling_height - CAMERA_HEIGHT
    radius = TARGET.marker_radius * k.fx / depth
    print(f"320x240 marker radius {radius:.2f} px at depth {depth} m")
    for name, pose in (("start", SCENARIO.start_low), ("goal", SCENARIO.goal)):
        s = k.project(camera_frame_points(pose, TARGET, CAMERA_HEIGHT))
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
