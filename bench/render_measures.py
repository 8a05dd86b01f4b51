"""The rendered-path study's measurements of each variant at one image size: the poses
(random visible ones, and sweeps towards each border), the time per frame of render and
extract, the centroid and depth errors, the markers lost near the border, and a profile of
the baseline's parts."""

from __future__ import annotations

import time

import cv2
import numpy as np
from render_variants import DEPTH, SCENARIO, SWEEPS, TARGET, VARIANTS, make_scene

from vbc_trl import load_scenario
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor
from vbc_trl.sim.features import AnalyticProjector
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import pybullet
from vbc_trl.sim.target import MARKER_COLOURS, camera_frame_points


def visible_poses(k, n: int, seed: int) -> np.ndarray:
    """``n`` random poses around the target, any yaw, from which every disc lies two radii
    inside the image (``tests/sim/test_scene.py::random_visible_poses``)."""
    margin = 2 * TARGET.marker_radius * k.fx / DEPTH
    rng = np.random.default_rng(seed)
    centre = TARGET.markers_xy.mean(axis=0)
    poses = []
    while len(poses) < n:
        pose = np.array([*rng.uniform(centre - 0.45, centre + 0.45), rng.uniform(-np.pi, np.pi)])
        if k.contains(
            k.project(camera_frame_points(pose, TARGET, camera_height())), margin=margin
        ).all():
            poses.append(pose)
    return np.array(poses)


def _border_distance(k, s):
    u, v = s[..., 0], s[..., 1]
    return np.minimum.reduce([u + 0.5, k.width - 0.5 - u, v + 0.5, k.height - 0.5 - v])


def sweep_poses(k, step_px: float) -> list[tuple[int, np.ndarray, float]]:
    """``(sweep index, pose, distance of the leading marker centre to the border in px)``
    with that distance between ``radius - 3`` and ``radius + 4`` px."""
    radius = TARGET.marker_radius * k.fx / DEPTH
    centre = TARGET.markers_xy.mean(axis=0)
    out = []
    for index, (direction, yaw_deg) in enumerate(SWEEPS):
        direction = np.asarray(direction, dtype=np.float64)
        for t in np.arange(0.0, 1.2, step_px * DEPTH / k.fx):
            pose = np.array([*(centre + t * direction), np.radians(yaw_deg)])
            d = _border_distance(
                k, k.project(camera_frame_points(pose, TARGET, camera_height()))
            ).min()
            if radius - 3 < d < radius + 4:
                out.append((index, pose, float(d)))
    return out


def measure_size(
    width: int, height: int, names, *, n_poses, repeats, sweep_step, seed
) -> list[dict]:
    camera = CameraModel(width=width, height=height)
    k = camera.intrinsics()
    projector = AnalyticProjector(k, marker_radius_m=TARGET.marker_radius)
    poses = visible_poses(k, n_poses, seed)
    truth = k.project(camera_frame_points(poses, TARGET, camera_height()))
    sweep = sweep_poses(k, sweep_step)
    analytic_found = np.array(
        [
            projector.project(camera_frame_points(p, TARGET, camera_height())).found
            for _, p, _ in sweep
        ]
    )
    variants = {name: VARIANTS[name][0](width, height) for name in names}
    try:
        for v in variants.values():  # warm-up
            v.extract(v.render(poses[0]))
        timings = {name: [] for name in names}
        for _ in range(repeats):
            for name, v in variants.items():
                t_render = t_extract = 0.0
                for pose in poses:
                    t0 = time.perf_counter()
                    image = v.render(pose)
                    t1 = time.perf_counter()
                    v.extract(image)
                    t2 = time.perf_counter()
                    t_render += t1 - t0
                    t_extract += t2 - t1
                timings[name].append((1e3 * t_render / len(poses), 1e3 * t_extract / len(poses)))
        features = {name: [v.extract(v.render(p)) for p in poses] for name, v in variants.items()}
        swept = {
            name: np.array([v.extract(v.render(p)).found for _, p, _ in sweep])
            for name, v in variants.items()
        }
    finally:
        for v in variants.values():
            v.close()
    base_s = np.array([f.s for f in features["baseline"]]) if "baseline" in features else None
    base_found = swept.get("baseline")
    rows = []
    for name in names:
        s = np.array([f.s for f in features[name]])
        depth = np.array([f.depth for f in features[name]])
        found = np.array([f.found for f in features[name]])
        err = np.linalg.norm(s - truth, axis=-1)[found]
        render_ms = np.array([t[0] for t in timings[name]])
        extract_ms = np.array([t[1] for t in timings[name]])
        row = {
            "size": f"{width}x{height}",
            "variant": name,
            "description": VARIANTS[name][1],
            "render_ms": float(np.median(render_ms)),
            "extract_ms": float(np.median(extract_ms)),
            "total_ms": float(np.median(render_ms + extract_ms)),
            "render_ms_rounds": render_ms.round(4).tolist(),
            "extract_ms_rounds": extract_ms.round(4).tolist(),
            "poses": len(poses),
            "lost_on_visible_poses": int((~found).sum()),
            "centroid_err_mean_px": float(err.mean()) if err.size else None,
            "centroid_err_max_px": float(err.max()) if err.size else None,
            "depth_err_mean_mm": float(1e3 * np.abs(depth[found] - DEPTH).mean())
            if err.size
            else None,
            "depth_err_max_mm": float(1e3 * np.abs(depth[found] - DEPTH).max())
            if err.size
            else None,
            "sweep_poses": len(sweep),
            "sweep_differs_from_analytic": int((swept[name] != analytic_found).any(-1).sum()),
        }
        if base_s is not None:
            both = found & np.isfinite(base_s[..., 0])
            diff = np.linalg.norm(s - base_s, axis=-1)[both]
            row["max_diff_from_baseline_px"] = float(diff.max()) if diff.size else None
            row["sweep_differs_from_baseline"] = int((swept[name] != base_found).any(-1).sum())
        rows.append(row)
    return rows


def profile_baseline(width: int, height: int, repeats: int) -> dict:
    """Median ms of the baseline's parts on the paper's start pose."""
    scene = make_scene(width, height)
    pose = load_scenario(SCENARIO).start_low
    projection = scene.camera.projection_matrix()
    extractor = ContourExtractor(MARKER_COLOURS)
    rgba, buffer, _ = scene.camera_buffers(pose, width, height, projection, segmentation=False)
    rgb, depth = scene.render(pose)
    mask = cv2.inRange(rgb, extractor._lower[0], extractor._upper[0])
    n = max(20, int(2e5 / (width * height) * 20))

    def ms(fn) -> float:
        rounds = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            rounds.append(1e3 * (time.perf_counter() - t0) / n)
        return float(np.median(rounds))

    try:
        out = {
            "render (PyBulletScene.render)": ms(lambda: scene.render(pose)),
            "getCameraImage, no mask": ms(
                lambda: scene.camera_buffers(pose, width, height, projection, segmentation=False)
            ),
            "getCameraImage, with mask": ms(
                lambda: scene.camera_buffers(pose, width, height, projection, segmentation=True)
            ),
            "view_matrix": ms(lambda: scene.view_matrix(pose)),
            "RGBA to RGB (cv2.cvtColor)": ms(
                lambda: cv2.cvtColor(
                    np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4), cv2.COLOR_RGBA2RGB
                )
            ),
            "depth buffer to metres (float64)": ms(
                lambda: scene.camera.depth_from_buffer(np.asarray(buffer).reshape(height, width))
            ),
            "extract (ContourExtractor)": ms(lambda: extractor.extract(rgb, depth)),
            "one cv2.inRange, full image": ms(
                lambda: cv2.inRange(rgb, extractor._lower[0], extractor._upper[0])
            ),
            "one cv2.findContours, full image": ms(
                lambda: cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            ),
            "extract (crop=True)": ms(
                lambda: ContourExtractor(MARKER_COLOURS, crop=True).extract(rgb, depth)
            ),
        }
        view = scene.view_matrix(pose)
        flat = {"lightAmbientCoeff": 1.0, "lightDiffuseCoeff": 0.0, "lightSpecularCoeff": 0.0}
        # shadow is given every time: PyBullet keeps the last value when it is left out
        for name, kwargs in (
            ("getCameraImage, shadow=1", {"shadow": 1} | flat),
            ("getCameraImage, default lighting", {"shadow": 0}),
        ):
            out[name] = ms(
                lambda kwargs=kwargs: pybullet.getCameraImage(
                    width,
                    height,
                    viewMatrix=view,
                    projectionMatrix=projection,
                    renderer=pybullet.ER_TINY_RENDERER,
                    flags=pybullet.ER_NO_SEGMENTATION_MASK,
                    physicsClientId=scene.client,
                    **kwargs,
                )
            )
        pybullet.removeBody(scene.board_body, physicsClientId=scene.client)
        out["getCameraImage, no mask, board removed"] = ms(
            lambda: scene.camera_buffers(pose, width, height, projection, segmentation=False)
        )
    finally:
        scene.close()
    return {k: round(v, 4) for k, v in out.items()}
