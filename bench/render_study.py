"""Rendered-path study: the cost and the accuracy of ways to render and extract the markers.

Each variant renders the ceiling target with PyBullet's tiny renderer and extracts the four
marker centroids and depths, in full-image pixel coordinates. For each image size the script
measures, over the same poses:

* time per frame, split into render (``PyBulletScene.render`` or the variant's equivalent)
  and extract; every variant runs over all poses once per round, the variants interleaved,
  for ``--repeats`` rounds; the table gives the median over rounds of the per-frame mean
  (the spread over rounds is in the JSON);
* centroid error against the analytic pinhole projection (mean and max over markers and
  poses from which every marker is well inside the image) and the largest difference from
  the baseline's centroids; depth error against the true depth, 2.0 m;
* lost markers near the border: the target slid towards each border in ``--sweep-step`` px
  steps around the place where the leading disc reaches it (as in
  ``tests/test_features.py``); the number of sweep poses whose ``found`` differs from the
  baseline's, and from the analytic projector's.

It also profiles the baseline's parts on one pose and measures which fraction of the image
the predicted windows (``vbc_trl.sim.render_window.image_window``) cover over analytic episodes from the
starts of ``envs/paper.yaml`` and ``envs/random.yaml``. Results: ``docs/rendered_path.md``.

    python bench/render_study.py --out /tmp/render_study.json
    python bench/render_study.py --sizes 320x240 --variants baseline,roi_markers --repeats 3
    python bench/render_study.py --variants baseline --poses 20 --loop --out /tmp/loop.json

``--loop`` adds the raw rendered servo loop (batch 1, reset on done) with each of the scene
options of the simulator, at each size, three rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata

import cv2
import numpy as np

from vbc_trl import load_scenario
from vbc_trl.control.loop import make_loop
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor, features_from_masks
from vbc_trl.sim.features import AnalyticProjector, Features
from vbc_trl.sim.render_window import image_window, window_projection_matrix
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import PyBulletScene, pybullet
from vbc_trl.sim.target import MARKER_COLOURS, camera_frame_points

SIZES = ("160x120", "320x240", "640x480")
SCENARIO = "paper"
TARGET = load_scenario(SCENARIO).target
DEPTH = TARGET.ceiling_height - camera_height()
#: (direction of the robot's slide in the world, yaw in degrees), as in tests/test_features.py
SWEEPS = (((1, 0), 0.0), ((-1, 0), 0.0), ((0, 1), 0.0), ((0, -1), 0.0), ((0.6, 0.8), 25.0))


# -- variants ---------------------------------------------------------------------------------
@dataclass
class Variant:
    """A way to get features from a pose: ``render(pose) -> image``, ``extract(image)``."""

    render: Callable
    extract: Callable[..., Features]
    close: Callable[[], None]


def _scene(width: int, height: int, *, window: str = "full", board: bool = True) -> PyBulletScene:
    camera = CameraModel(width=width, height=height)
    return PyBulletScene(TARGET, camera, window=window, board=board)


def _scene_variant(width, height, *, window="full", board=True, crop=False) -> Variant:
    scene = _scene(width, height, window=window, board=board)
    extractor = ContourExtractor(MARKER_COLOURS, crop=crop)
    return Variant(scene.render, lambda image: extractor.extract(*image), scene.close)


def _seg_mask_render_variant(width, height) -> Variant:
    """Today's extraction; the render asks for the segmentation mask and drops it."""
    scene = _scene(width, height)
    extractor = ContourExtractor(MARKER_COLOURS)
    projection = scene.camera.projection_matrix()

    def render(pose):
        rgba, buffer, _ = scene.camera_buffers(pose, width, height, projection, segmentation=True)
        rgb = cv2.cvtColor(
            np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4), cv2.COLOR_RGBA2RGB
        )
        return rgb, scene.camera.depth_from_buffer(np.asarray(buffer).reshape(height, width))

    return Variant(render, lambda image: extractor.extract(*image), scene.close)


def _seg_mask_variant(width, height) -> Variant:
    """Markers found by body id in the segmentation mask instead of by colour; no RGB."""
    scene = _scene(width, height)
    projection = scene.camera.projection_matrix()
    ids = [int(b) for b in scene.marker_bodies]

    def render(pose):
        _, buffer, seg = scene.camera_buffers(pose, width, height, projection, segmentation=True)
        depth = scene.camera.depth_from_buffer(np.asarray(buffer).reshape(height, width))
        return np.asarray(seg, dtype=np.int32).reshape(height, width), depth

    def extract(image):
        seg, depth = image
        masks = [cv2.compare(seg, b, cv2.CMP_EQ) for b in ids]
        return features_from_masks(masks, depth, (0, 0), (width, height))

    return Variant(render, extract, scene.close)


def _window_only_variant(width, height, *, board=True) -> Variant:
    """The marker window rendered and extracted on its own, with no full-size canvas: what
    ``window='markers'`` could give if the extractor took a window and its origin."""
    scene = _scene(width, height, board=board)
    camera = scene.camera
    k = camera.intrinsics()
    projection = camera.projection_matrix()
    extractor = ContourExtractor(MARKER_COLOURS)
    empty = (np.zeros((1, 1, 3), np.uint8), np.ones((1, 1)), (0, 0))

    def render(pose):
        window = image_window(pose, TARGET, k, scene.camera_height, board=False)
        if window is None:
            return empty
        j0, i0, w, h = window
        rgb, depth = scene.draw(pose, w, h, window_projection_matrix(projection, width, height, window))
        return rgb, depth, (j0, i0)

    def extract(image):
        rgb, depth, origin = image
        masks = [
            cv2.inRange(rgb, lo, hi)
            for lo, hi in zip(extractor._lower, extractor._upper, strict=True)
        ]
        return features_from_masks(masks, depth, origin, (width, height))

    return Variant(render, extract, scene.close)


def _half_variant(width, height) -> Variant:
    """Render at half the width and height; centroids mapped to the full image:
    ``u = 2 u_half``, ``v = 2 v_half + 1`` (both principal points follow
    ``cx = W / 2``, ``cy = H / 2 - 1``)."""
    scene = _scene(width // 2, height // 2)
    extractor = ContourExtractor(MARKER_COLOURS, crop=True)

    def extract(image):
        f = extractor.extract(*image)
        return Features(f.s * 2.0 + np.array([0.0, 1.0]), f.depth, f.found)

    return Variant(scene.render, extract, scene.close)


#: name -> (builder(width, height), what it is)
VARIANTS: dict[str, tuple[Callable[[int, int], Variant], str]] = {
    "baseline": (lambda w, h: _scene_variant(w, h), "today: full render, 4 colour passes"),
    "seg_mask_render": (
        _seg_mask_render_variant,
        "baseline, but the render also returns the segmentation mask",
    ),
    "seg_mask": (_seg_mask_variant, "segmentation mask, markers found by body id"),
    "crop": (
        lambda w, h: _scene_variant(w, h, crop=True),
        "full render, ContourExtractor(crop=True)",
    ),
    "roi_target": (
        lambda w, h: _scene_variant(w, h, window="target"),
        "PyBulletScene(window='target')",
    ),
    "roi_target_crop": (
        lambda w, h: _scene_variant(w, h, window="target", crop=True),
        "window='target' + crop=True",
    ),
    "roi_markers": (
        lambda w, h: _scene_variant(w, h, window="markers", crop=True),
        "window='markers' + crop=True",
    ),
    "roi_markers_window_only": (
        _window_only_variant,
        "marker window rendered and extracted alone (no canvas)",
    ),
    "half": (_half_variant, "render at half size + crop=True, centroids scaled up"),
    "no_board": (
        lambda w, h: _scene_variant(w, h, board=False, crop=True),
        "PyBulletScene(board=False) + crop=True",
    ),
    "no_board_roi_markers": (
        lambda w, h: _scene_variant(w, h, window="markers", board=False, crop=True),
        "board=False + window='markers' + crop=True",
    ),
}


# -- poses ------------------------------------------------------------------------------------
def visible_poses(k, n: int, seed: int) -> np.ndarray:
    """``n`` random poses around the target, any yaw, from which every disc lies two radii
    inside the image (``tests/test_scene.py::random_visible_poses``)."""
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


# -- measurements -----------------------------------------------------------------------------
def measure_size(
    width: int, height: int, names, *, n_poses, repeats, sweep_step, seed
) -> list[dict]:
    camera = CameraModel(width=width, height=height)
    k = camera.intrinsics()
    radius = TARGET.marker_radius * k.fx / DEPTH
    projector = AnalyticProjector(k, marker_radius_px=radius)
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
    scene = _scene(width, height)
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


def window_coverage(episodes: int, seed: int) -> dict:
    """Fraction of the 320x240 image that the predicted windows cover, over analytic
    episodes (the constant Jacobian mix x = 0, D-JM, default dynamics) from each scenario's
    starts."""
    out = {}
    for scenario in ("paper", "random"):
        loop = make_loop(scenario, "analytic", seed)
        sim = loop.sim
        k, target = sim.camera, sim.scenario.target
        fractions = {"target": [], "markers": []}
        steps = 0
        try:
            for _ in range(episodes):
                m = loop.reset().measurement
                while True:
                    for name in fractions:
                        w = image_window(
                            m.pose[0], target, k, camera_height(), board=name == "target"
                        )
                        fractions[name].append(
                            0.0 if w is None else w[2] * w[3] / (k.width * k.height)
                        )
                    steps += 1
                    if m.lost[0] or m.success[0] or m.truncated[0]:
                        break
                    m = loop.step(0.0).measurement
        finally:
            loop.close()
        out[scenario] = {"episodes": episodes, "frames": steps} | {
            name: {
                "mean": float(np.mean(f)),
                "median": float(np.median(f)),
                "p95": float(np.percentile(f, 95)),
                "max": float(np.max(f)),
            }
            for name, f in fractions.items()
        }
    return out


#: (window, board, crop) of the scenes and extractor in the servo-loop rows
LOOP_CONFIGS = (
    ("full", True, False),
    ("target", True, True),
    ("markers", True, True),
    ("markers", False, True),
)


def servo_loop(width: int, height: int, seconds: float, repeats: int, seed: int) -> list[dict]:
    """Robot-steps per second of the raw rendered servo loop (batch 1, the constant Jacobian
    mix x = 0, reset on done) with each ``LOOP_CONFIGS`` entry as the simulator's
    ``render_window``, ``board`` and ``extractor_crop``. Configurations interleaved,
    ``repeats`` rounds of 1 s warm-up plus ``seconds`` timed."""

    def run(window: str, board: bool, crop: bool) -> float:
        loop = make_loop("paper", "rendered", seed, width=width, height=height,
                         render_window=window, board=board, extractor_crop=crop)
        try:
            loop.reset()
            steps, t0, timed_from = 0, time.perf_counter(), None
            while True:
                cycle = loop.step(0.0)
                if cycle.done[0]:
                    loop.reset()
                now = time.perf_counter()
                if timed_from is None:
                    if now - t0 >= 1.0:
                        timed_from = now
                    continue
                steps += 1
                if now - timed_from >= seconds:
                    return steps / (now - timed_from)
        finally:
            loop.close()

    speeds = {c: [] for c in LOOP_CONFIGS}
    for _ in range(repeats):
        for c in LOOP_CONFIGS:
            speeds[c].append(run(*c))
    return [
        {
            "size": f"{width}x{height}",
            "window": c[0],
            "board": c[1],
            "crop": c[2],
            "steps_per_s": float(np.median(v)),
            "steps_per_s_rounds": [round(x, 1) for x in v],
        }
        for c, v in speeds.items()
    ]


# -- driver -----------------------------------------------------------------------------------
def machine_info() -> dict:
    cpu_model = None
    try:
        with open("/proc/cpuinfo") as f:
            cpu_model = next(
                (ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), None
            )
    except OSError:
        pass

    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    return {
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu_model,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": version("numpy"),
        "pybullet": version("pybullet"),
        "opencv": cv2.__version__,
        "loadavg_1_5_15": [round(x, 2) for x in os.getloadavg()],
    }


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict]) -> None:
    base = {r["size"]: r["total_ms"] for r in rows if r["variant"] == "baseline"}
    print(
        "| size | variant | render ms | extract ms | total ms | x baseline | err mean px | err max px "
        "| max diff vs baseline px | depth err mean/max mm | sweep poses differing vs baseline / vs analytic |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        speedup = base[r["size"]] / r["total_ms"] if r["size"] in base else None
        print(
            f"| {r['size']} | {r['variant']} | {r['render_ms']:.3f} | {r['extract_ms']:.3f} "
            f"| {r['total_ms']:.3f} | {_fmt(speedup, '.2f')} | {_fmt(r['centroid_err_mean_px'], '.3f')} "
            f"| {_fmt(r['centroid_err_max_px'], '.3f')} | {_fmt(r.get('max_diff_from_baseline_px'), '.3f')} "
            f"| {_fmt(r['depth_err_mean_mm'], '.2f')}/{_fmt(r['depth_err_max_mm'], '.2f')} "
            f"| {r.get('sweep_differs_from_baseline', '-')}/{r['sweep_differs_from_analytic']} of {r['sweep_poses']} |"
        )


def parse_args(argv=None) -> argparse.Namespace:
    from vbc_trl.runs.cli import ArgumentParser, int_at_least, names_arg, positive_float

    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sizes",
        type=names_arg(SIZES, "size"),
        default=list(SIZES),
        help=f"comma-separated, from {', '.join(SIZES)} (default: all)",
    )
    parser.add_argument(
        "--variants",
        type=names_arg(VARIANTS, "variant"),
        default=list(VARIANTS),
        help=f"comma-separated, from {', '.join(VARIANTS)} (default: all; "
        "baseline is always added)",
    )
    parser.add_argument(
        "--poses", type=int_at_least(1), default=100, help="poses per size (default 100)"
    )
    parser.add_argument(
        "--repeats",
        type=int_at_least(1),
        default=5,
        help="timing rounds; the median is reported (default 5)",
    )
    parser.add_argument(
        "--sweep-step",
        type=positive_float,
        default=0.1,
        help="px between border-sweep poses (default 0.1)",
    )
    parser.add_argument(
        "--episodes",
        type=int_at_least(1),
        default=20,
        help="analytic episodes per scenario for the window coverage (default 20)",
    )
    parser.add_argument(
        "--loop",
        action="store_true",
        help="also time the raw rendered servo loop with the scene options, at each size",
    )
    parser.add_argument(
        "--loop-seconds",
        type=positive_float,
        default=6.0,
        help="timed seconds per servo-loop round (default 6)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the results as JSON to this path")
    args = parser.parse_args(argv)
    if "baseline" not in args.variants:
        args.variants.insert(0, "baseline")
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    started = time.time()
    result = {
        "machine": machine_info(),
        "args": {k: v for k, v in vars(args).items() if k != "out"},
    }
    result["profile"] = {}
    rows = []
    for size in args.sizes:
        w, h = (int(x) for x in size.split("x"))
        result["profile"][size] = profile_baseline(w, h, args.repeats)
        rows += measure_size(
            w,
            h,
            args.variants,
            n_poses=args.poses,
            repeats=args.repeats,
            sweep_step=args.sweep_step,
            seed=args.seed,
        )
    result["rows"] = rows
    if args.loop:
        result["servo_loop"] = []
        for size in args.sizes:
            w, h = (int(x) for x in size.split("x"))
            result["servo_loop"] += servo_loop(
                w, h, args.loop_seconds, min(args.repeats, 3), args.seed
            )
    result["window_coverage_320x240"] = window_coverage(args.episodes, args.seed)
    result["machine"]["loadavg_1_5_15_end"] = [round(x, 2) for x in os.getloadavg()]
    result["seconds"] = round(time.time() - started, 1)
    print_table(rows)
    print()
    for size, parts in result["profile"].items():
        print(f"profile {size}: " + "; ".join(f"{k} {v:.3f} ms" for k, v in parts.items()))
    for scenario, cov in result["window_coverage_320x240"].items():
        print(
            f"window coverage {scenario} ({cov['episodes']} episodes, {cov['frames']} frames): "
            + "; ".join(
                f"{name} mean {cov[name]['mean']:.3f} p95 {cov[name]['p95']:.3f} max {cov[name]['max']:.3f}"
                for name in ("target", "markers")
            )
        )
    for r in result.get("servo_loop", []):
        print(
            f"servo loop {r['size']} window={r['window']} board={r['board']} crop={r['crop']}: "
            f"{r['steps_per_s']:.1f} robot-steps/s (rounds {r['steps_per_s_rounds']})"
        )
    print(f"machine: {result['machine']}; {result['seconds']} s")
    if args.out:
        from vbc_trl.store.files import atomic_output

        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with atomic_output(args.out) as tmp:
            tmp.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
