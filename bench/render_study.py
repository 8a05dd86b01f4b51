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
  ``tests/sim/test_features.py``); the number of sweep poses whose ``found`` differs from the
  baseline's, and from the analytic projector's.

It also profiles the baseline's parts on one pose and measures which fraction of the image
the predicted windows (``vbc_trl.sim.render_window.image_window``) cover over analytic episodes from the
starts of ``envs/paper.yaml`` and ``envs/random.yaml``. The variants are in
``render_variants.py``, the measurements in ``render_measures.py``. Results:
``docs/rendered_path.md``.

    python bench/render_study.py --out render_study.json
    python bench/render_study.py --sizes 320x240 --variants baseline,roi_markers --repeats 3
    python bench/render_study.py --variants baseline --poses 20 --loop --out loop.json

``--loop`` adds the raw rendered servo loop (batch 1, reset on done) with each of the scene
options of the simulator, at each size, three rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import cv2
import numpy as np
from machine import machine_info
from render_measures import measure_size, profile_baseline
from render_variants import VARIANTS

from vbc_trl.control.loop import make_loop
from vbc_trl.sim.render_window import image_window
from vbc_trl.sim.robot import camera_height

SIZES = ("160x120", "320x240", "640x480")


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
        "machine": machine_info() | {"opencv": cv2.__version__,
                                     "loadavg_1_5_15": [round(x, 2) for x in os.getloadavg()]},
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
