"""The rendered-path study's measurements (``bench/render_measures.py``) on a few poses: the
baseline, the simulator's own render and extraction, finds every marker of a visible pose
within a fraction of a pixel of the pinhole projection and at the true depth, and the
half-size variant's centroids, mapped back to the full image, agree with it to about a pixel."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import render_measures  # noqa: E402  (the bench's modules import each other as top-level modules)
from render_variants import DEPTH, TARGET  # noqa: E402

from vbc_trl.sim.camera import CameraModel  # noqa: E402
from vbc_trl.sim.robot import camera_height  # noqa: E402
from vbc_trl.sim.target import camera_frame_points  # noqa: E402


def test_the_baseline_matches_the_pinhole_projection_and_the_half_size_variant_follows():
    rows = render_measures.measure_size(160, 120, ["baseline", "half"], n_poses=3, repeats=1,
                                        sweep_step=2.0, seed=0)
    baseline, half = rows
    assert [r["variant"] for r in rows] == ["baseline", "half"]
    assert baseline["lost_on_visible_poses"] == 0
    assert baseline["centroid_err_max_px"] < 0.5
    assert baseline["max_diff_from_baseline_px"] == 0.0
    assert baseline["sweep_differs_from_baseline"] == 0
    assert abs(baseline["depth_err_mean_mm"]) < 10.0  # of DEPTH = 2 m
    assert half["lost_on_visible_poses"] == 0
    assert half["max_diff_from_baseline_px"] < 1.5


def test_visible_poses_keep_every_marker_two_radii_inside_the_image():
    k = CameraModel(width=160, height=120).intrinsics()
    poses = render_measures.visible_poses(k, 5, seed=1)
    margin = 2 * TARGET.marker_radius * k.fx / DEPTH
    s = k.project(camera_frame_points(poses, TARGET, camera_height()))
    assert poses.shape == (5, 3)
    assert np.all(s[..., 0] >= margin - 0.5)
    assert np.all(s[..., 0] <= k.width - 0.5 - margin)
