"""Throughput benchmark: robot-steps per second and peak RSS of the servo loop, raw and through
TorchRL collectors, gymnasium's AsyncVectorEnv for reference, and real training.

The rows (``rows.py``, ``training_rows.py``) drive the same closed loop with the same policy,
the constant action ``0.0`` (the Jacobian mix ``x = 0.5``, A-JM). In mode ``analytic`` two
more rows set the scale: ``twin_ref``, the plain numpy model of the planar loop in the
project's ``shared/bench/twin_ref.py`` (skipped, and said so, where it is not beside the
checkout), and ``raw_batched``, the simulator core without TorchRL at the batch size. A robot-step is one control
cycle of one robot, so a batched step of B robots counts B. Each row runs in a fresh
subprocess (this script with the hidden ``--row NAME MODE`` flag) so that its peak RSS is its
own; for multi-process rows the peak RSS is the sum of the peak RSS (``VmHWM``) of the row
process and of all its descendants, read just before they are shut down (shared pages, e.g.
the torch libraries, count once per process). A warm-up (construction, first reset, first
batch plus ``rows.WARMUP_S``) is excluded from the timing.

The training rows (mode ``analytic`` only) run each recipe on its defaults for
``--train-epochs`` epochs and read its CSV log: ``train_dspg_w1`` and ``train_dspg_w2``
(``recipes/dspg.py`` with 1 and 2 collector workers), ``train_reinforce_w2`` and
``train_ppo_w2``, and ``train_reinforce_seeds5_w2`` and ``train_ppo_seeds5_w2`` (the same as
jobs of five seeds, the frames summed over the seeds); robot-steps (frames) per second of training, collection plus updates, over
epochs 2..E, and the rate of the collection alone and of the update alone (the recipes log
each epoch's parts). ``--seconds`` and ``--batch`` do not apply to them; the recipe's own
config does, with ``--train-override`` Hydra overrides (then no target applies to them).
``ppo_update_torch`` (``ppo_floor.py``) is PPO's update alone in plain torch at the sizes of
``train_ppo_w2`` (the same overrides apply): an upper bound on how fast that row's update,
and so its loop, can run.

With ``--repeats N`` the plan runs N times interleaved; a row reports its median, and the
targets are also given per repeat, beside the CPU steal of each repeat (time the hypervisor
took: on a shared host, a slow spell shows there).

    python bench/throughput.py                       # every mode, results in bench/results.json
    python bench/throughput.py --modes analytic --seconds 3 --batch 64
    python bench/throughput.py --modes analytic --rows train_dspg_w1,train_dspg_w2 --out /tmp/train.json
    python bench/throughput.py --modes analytic --rows multisync2_batched,train_ppo_w2 --train-override env.batch_size=256
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np
import ppo_floor
import rows as row_module
import training_rows
from machine import cpu_ticks, machine_info, steal_percent
from rows import MODES, SCENARIO, WARMUP_S, RowSettings, Timing

ROWS = {**row_module.ROWS, **training_rows.ROWS, **ppo_floor.ROWS}
#: rows run for each mode (the 640x480 mode is too slow for the batched rows to be useful;
#: the numpy reference, the batched raw loop, the training rows and PPO's update floor are
#: analytic rows)
ANALYTIC_ONLY = ("twin_ref", "raw_batched")
MODE_ROWS = {mode: tuple(n for n in row_module.ROWS if n not in ANALYTIC_ONLY) for mode in MODES}
MODE_ROWS["rendered_640x480"] = ("raw", "collector_b1")
MODE_ROWS["analytic"] = tuple(ROWS)
DEFAULT_SECONDS = {"analytic": 5.0}  # rendered modes: RENDERED_SECONDS
RENDERED_SECONDS = 8.0
DEFAULT_BATCH = {"analytic": 256}  # rendered modes: RENDERED_BATCH
RENDERED_BATCH = 4
#: env steps (time dimension) per collector batch and per worker
STEPS_PER_BATCH = {"analytic": 64}  # rendered modes: RENDERED_STEPS_PER_BATCH
RENDERED_STEPS_PER_BATCH = 8
ROW_MARKER = "THROUGHPUT_ROW "
DEFAULT_TRAIN_EPOCHS = 50
#: The throughput targets, each a ratio of rows measured in one run (or a rate): key of
#: ``ratios`` -> minimum. "One worker" is one collector process over a batched env, as the
#: recipe runs it: 2 workers >= 1.8x one worker, and one worker >= 0.9x the raw loop.
TARGETS = {
    "analytic multisync2_batched steps/s": 50_000,
    "analytic multisync2_batched/gym_async2": 20.0,
    "rendered_320x240 multisync2_batched/collector_batched": 1.8,
    "rendered_320x240 multisync2_batched/gym_async2": 1.2,
    "rendered_320x240 collector_batched/raw": 0.9,
    "analytic train_dspg_w2/train_dspg_w1": 1.7,
    "analytic train_ppo_w2/multisync2_batched": 0.5,
    "analytic train_ppo_seeds5_w2/train_ppo_w2": 3.0,
    "analytic train_reinforce_seeds5_w2/train_reinforce_w2": 3.0,
    "analytic train_ppo_seeds5_w2 update alone/train_ppo_w2 update alone": 1.5,
    "analytic raw_batched/twin_ref": 0.33,
    "analytic collector_batched/raw_batched": 0.6,
    "analytic multisync2_batched/collector_batched": 1.6,
}
#: Levels reported beside the targets, not targets: a batch-1 collector at 0.9x the raw
#: rendered loop needs a raw step of ~11 ms (``bench/collector_floor.py`` measures why a
#: 3.4 ms step cannot: TorchRL alone costs more than 0.1 / 0.9 of it); PPO's training loop
#: at 0.5x the two-worker collector needs its collection alone and its update alone each to
#: be at least that fast (``PART_PAIRS``), and so does PPO's update in plain torch at the
#: recipe's sizes (``ppo_floor``), which the recipe's update cannot outrun.
REFERENCES = {"rendered_320x240 collector_b1/raw": 0.9,
              "analytic train_ppo_w2 collect alone/multisync2_batched": 0.5,
              "analytic train_ppo_w2 update alone/multisync2_batched": 0.5,
              "analytic ppo_update_torch/multisync2_batched": 0.5}
#: (label, path suffix, function name) whose cumulative time the profile summary reports
PROFILE_POINTS = (
    ("collector rollout (all)", "torchrl/collectors/_single.py", "rollout"),
    ("  EnvBase.step_and_maybe_reset", "torchrl/envs/common.py", "_step_and_maybe_reset"),
    ("    VisualServoEnv._step", "vbc_trl/rl/env.py", "_step"),
    ("    VisualServoEnv.maybe_reset", "vbc_trl/rl/env.py", "maybe_reset"),
    ("    VisualServoEnv._reset", "vbc_trl/rl/env.py", "_reset"),
    ("      ServoLoop.step", "vbc_trl/control/loop.py", "step"),
    ("        ServoLoop.command (eq. 3)", "vbc_trl/control/loop.py", "command"),
    ("        ServoSimulator.step", "vbc_trl/sim/simulator.py", "step"),
    ("        ServoSimulator.reset", "vbc_trl/sim/simulator.py", "reset"),
    ("          features (render + extract)", "vbc_trl/sim/simulator.py", "_measure_points"),
    ("            PyBulletScene.render", "vbc_trl/sim/scene.py", "render"),
    ("              pybullet.getCameraImage", "~", "<built-in method pybullet.getCameraImage>"),
    ("            ContourExtractor.extract", "vbc_trl/sim/extraction.py", "extract"),
    ("          PyBulletScene.apply_twist", "vbc_trl/sim/scene.py", "apply_twist"),
    ("        eq. 15/17 (ServoSignals.step)", "vbc_trl/control/signals.py", "step"),
    ("      env output (_make_tensordict)", "vbc_trl/rl/env.py", "_make_tensordict"),
    ("  policy (TensorDictModule)", "tensordict/nn/common.py", "forward"),
    ("raw loop step (bench)", "bench/rows.py", "step"),
)


def settings_for(mode: str, args) -> RowSettings:
    rendered = MODES[mode][0] == "rendered"
    return RowSettings(
        mode=mode,
        seconds=args.seconds or DEFAULT_SECONDS.get(mode, RENDERED_SECONDS),
        batch=args.batch or DEFAULT_BATCH.get(mode, RENDERED_BATCH),
        steps_per_batch=STEPS_PER_BATCH.get(mode, RENDERED_STEPS_PER_BATCH),
        render_window=args.render_window if rendered else None,
        train_epochs=args.train_epochs,
        train_overrides=tuple(args.train_override),
    )


def profile_summary(stats_path: str, steps: int) -> str:
    """Cumulative time of ``PROFILE_POINTS`` in a saved profile, per robot-step."""
    import pstats

    stats = pstats.Stats(stats_path).stats
    total = sum(tt for _, _, tt, _, _ in stats.values())
    lines = [
        f"profiled {total:.2f} s of own time over {steps} robot-steps (cProfile inflates "
        "Python-heavy code):",
        f"{'':<40} {'cum s':>7} {'ms/step':>8} {'%':>6}",
    ]
    for label, suffix, func in PROFILE_POINTS:
        cum = sum(ct for (path, _, name), (_, _, _, ct, _) in stats.items()
                  if name == func and path.replace(os.sep, "/").endswith(suffix))
        if cum:
            lines.append(f"{label:<40} {cum:7.2f} {1e3 * cum / max(steps, 1):8.2f} {100 * cum / total:6.1f}")
    return "\n".join(lines)


def run_row(name: str, settings: RowSettings, profile: str | None = None) -> dict:
    timing = Timing(profile=bool(profile))
    try:
        n, elapsed, rss, *rates = ROWS[name](settings, timing)  # training rows: + their parts' rates
    except row_module.RowSkipped as skipped:
        return {"name": name, "mode": settings.mode, "steps_per_s": None, "peak_rss_mb": None,
                "skipped": str(skipped)}
    if profile:
        timing.profiler.dump_stats(profile)
        print(profile_summary(profile, n), file=sys.stderr)
    return {"name": name, "mode": settings.mode, "steps_per_s": round(n / elapsed, 2),
            "peak_rss_mb": round(rss, 1), **(rates[0] if rates else {})}


def spawn_row(name: str, settings: RowSettings, timeout: float) -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), "--row", name, settings.mode,
           "--seconds", repr(settings.seconds), "--batch", str(settings.batch),
           "--train-epochs", str(settings.train_epochs),
           *(f"--train-override={o}" for o in settings.train_overrides)]
    if settings.render_window is not None:
        cmd += ["--render-window", settings.render_window]
    failed = {"name": name, "mode": settings.mode, "steps_per_s": None, "peak_rss_mb": None}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**failed, "error": f"timed out after {timeout:.0f} s"}
    for line in proc.stdout.splitlines()[::-1]:
        if line.startswith(ROW_MARKER):
            return json.loads(line[len(ROW_MARKER):])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return {**failed, "error": f"exit {proc.returncode}: {tail}"}


def median_row(runs: list[dict]) -> dict:
    """One row from its repeats: the median steps/s (and of a training row's parts) and the
    largest peak RSS; every repeat's steps/s is kept under ``samples``. A failed repeat fails
    the row."""
    failed = [r for r in runs if r.get("error") or r.get("skipped")]
    if failed:
        return failed[0]
    row = dict(runs[0])
    for key in [k for k in row if k.endswith("steps_per_s")]:  # the row's and its parts' rates
        row[key] = round(float(np.median([r[key] for r in runs])), 2)
    row["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    if len(runs) > 1:
        row["samples"] = [r["steps_per_s"] for r in runs]
    return row


#: (numerator, denominator) rows whose ratio is reported in every mode that has both
RATIO_PAIRS = (
    ("raw_batched", "twin_ref"), ("collector_batched", "raw_batched"),
    ("collector_b1", "raw"), ("collector_batched", "raw"),
    ("multisync2_batched", "collector_batched"), ("multisync2_batched", "gym_async2"),
    ("train_dspg_w2", "train_dspg_w1"), ("train_reinforce_w2", "multisync2_batched"),
    ("train_ppo_w2", "multisync2_batched"), ("ppo_update_torch", "multisync2_batched"),
    ("train_ppo_w2 update alone", "ppo_update_torch"),
    ("train_ppo_seeds5_w2", "train_ppo_w2"), ("train_reinforce_seeds5_w2", "train_reinforce_w2"),
    ("train_ppo_seeds5_w2 update alone", "train_ppo_w2 update alone"),
    ("train_ppo_seeds5_w2 collect alone", "train_ppo_w2 collect alone"),
)


#: (training row, row): each timed part of the training row alone (``<part>_steps_per_s``,
#: the frames of its epochs over that part's seconds: its collection, its update) against
#: the row. The loop runs its parts one after the other, so it is slower than either alone:
#: each of these ratios bounds the loop's ratio to the same row.
PART_PAIRS = (("train_ppo_w2", "multisync2_batched"),)


def ratios(rows: list[dict]) -> dict:
    speed = {(r["name"], r["mode"]): r["steps_per_s"] for r in rows}
    speed.update({(f"{r['name']} {part} alone", r["mode"]): r[f"{part}_steps_per_s"]
                  for r in rows for part in training_rows.PARTS if r.get(f"{part}_steps_per_s")})
    out = {}
    if speed.get(("multisync2_batched", "analytic")):
        out["analytic multisync2_batched steps/s"] = speed[("multisync2_batched", "analytic")]
    parts = ((f"{a} {part} alone", b) for a, b in PART_PAIRS for part in training_rows.PARTS)
    for a, b in (*RATIO_PAIRS, *parts):
        for mode in MODES:
            if (a, mode) in speed and (b, mode) in speed:
                x, y = speed[(a, mode)], speed[(b, mode)]
                out[f"{mode} {a}/{b}"] = round(x / y, 3) if x and y else None
    return out


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict]) -> None:
    raw = {r["mode"]: r["steps_per_s"] for r in rows if r["name"] == "raw"}
    print(f"{'name':<20} {'mode':<18} {'steps/s':>10} {'x raw':>7} {'RSS MB':>8}")
    for r in rows:
        base = raw.get(r["mode"])
        rel = r["steps_per_s"] / base if r["steps_per_s"] and base else None
        print(f"{r['name']:<20} {r['mode']:<18} {_fmt(r['steps_per_s'], '10.1f')} "
              f"{_fmt(rel, '7.2f')} {_fmt(r['peak_rss_mb'], '8.0f')}"
              + (f"  ERROR {r['error']}" if r.get("error") else "")
              + (f"  skipped: {r['skipped']}" if r.get("skipped") else ""))


def parse_args(argv=None) -> argparse.Namespace:
    from vbc_trl.runs.cli import ArgumentParser, int_at_least, names_arg, positive_float
    from vbc_trl.store.options import RENDER_WINDOWS

    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modes", type=names_arg(MODES, "mode", all_word=True), action="extend",
                        default=None, help=f"comma- or space-separated, from {', '.join(MODES)} (default: all)")
    parser.add_argument("--seconds", type=positive_float, default=None,
                        help="timed seconds per row (default: 5 analytic, 8 rendered)")
    parser.add_argument("--batch", type=int_at_least(1), default=None,
                        help="robots per batched env (default: 256 analytic, 4 rendered)")
    parser.add_argument("--rows", type=names_arg(ROWS, "row"), action="extend", default=None,
                        help=f"comma- or space-separated, from {', '.join(ROWS)} (default: all of each mode's)")
    parser.add_argument("--train-epochs", type=int_at_least(2), default=DEFAULT_TRAIN_EPOCHS,
                        help=f"DSPG epochs of the training rows, timed over epochs 2..E (default: {DEFAULT_TRAIN_EPOCHS})")
    parser.add_argument("--train-override", metavar="KEY=VALUE", action="append", default=[],
                        help="a Hydra override the training rows add to the recipes' defaults (repeatable), "
                             "e.g. env.batch_size=256")
    parser.add_argument("--repeats", type=int_at_least(1), default=1,
                        help="run every row this many times, interleaved, and report the median (default: 1)")
    parser.add_argument("--render-window", choices=RENDER_WINDOWS, default=None,
                        help="how much of the image rendered modes draw (default: the simulator's, markers)")
    parser.add_argument("--out", default=os.path.join("bench", "results.json"))
    parser.add_argument("--row", nargs=2, metavar=("NAME", "MODE"), help=argparse.SUPPRESS)
    parser.add_argument("--profile", metavar="FILE", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.profile and args.row is None:
        parser.error("--profile needs --row NAME MODE")
    if args.row is not None:
        name, mode = args.row
        if name not in ROWS or mode not in MODES:
            parser.error(f"--row {name} {mode}: unknown row or mode")
        if name not in MODE_ROWS[mode]:
            parser.error(f"--row {name} {mode}: row {name} does not run in mode {mode}")
        if args.profile and name in training_rows.ROWS:
            parser.error("--profile does not apply to the training rows")
    if args.train_override and args.row is None:  # as the recipes check them: one line, exit 2
        from vbc_trl.recipes import CONFIG_DIR
        from vbc_trl.runs.cli import load_recipe_config

        readers = {**{name: spec[0] for name, spec in training_rows.TRAINING.items()},
                   **dict.fromkeys(ppo_floor.ROWS, ppo_floor.LEARNER)}
        for name, learner in readers.items():
            if args.rows is None or name in args.rows:
                load_recipe_config(CONFIG_DIR, learner, args.train_override)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.row is not None:
        name, mode = args.row
        print(ROW_MARKER + json.dumps(run_row(name, settings_for(mode, args), args.profile)), flush=True)
        return 0

    modes = list(dict.fromkeys(args.modes or MODES))
    selected = set(args.rows) if args.rows else None
    plan = [(name, mode) for mode in modes for name in MODE_ROWS[mode] if selected is None or name in selected]
    if not plan:
        print("no rows selected: see --modes and --rows", file=sys.stderr)
        return 2
    samples: dict[tuple[str, str], list[dict]] = {key: [] for key in plan}
    steal = []
    for repeat in range(args.repeats):  # interleaved, so that a slow spell hits every row
        before = cpu_ticks()
        for name, mode in plan:
            settings = settings_for(mode, args)
            if name in training_rows.ROWS:
                what = f"{settings.train_epochs} epochs"
                timeout = training_rows.train_timeout(settings.train_epochs) + 60
            else:
                what, timeout = f"{settings.seconds:g} s", 120 + 4 * settings.seconds
            print(f"running {name} / {mode} ({what}, repeat {repeat + 1}/{args.repeats}) ...",
                  file=sys.stderr, flush=True)
            samples[(name, mode)].append(spawn_row(name, settings, timeout))
        steal.append(steal_percent(before, cpu_ticks()))
    rows = [median_row(samples[key]) for key in plan]
    print_table(rows)
    tracked = ratios(rows)
    per_repeat = [ratios([samples[key][i] for key in plan]) for i in range(args.repeats)]
    # a training row run with overrides is not the recipe on its defaults: no target applies
    targets = {key: level for key, level in TARGETS.items()
               if not (args.train_override and any(name in key for name in training_rows.ROWS))}
    targets_per_repeat = {key: [r.get(key) for r in per_repeat] for key in tracked if key in targets}
    references_per_repeat = {key: [r.get(key) for r in per_repeat] for key in tracked if key in REFERENCES}
    if args.train_override:
        print(f"training rows with {' '.join(args.train_override)}: their ratios are not checked against the targets")
    for key, value in tracked.items():
        check = ""
        if key in targets and value is not None:
            check = "  OK" if value >= targets[key] else f"  BELOW {targets[key]:g}"
        elif key in REFERENCES and value is not None:
            check = f"  (reference level {REFERENCES[key]:g}, not a target)"
        print(f"{key}: {_fmt(value, '.3f')}{check}")
    if args.repeats > 1:
        for key, values in {**targets_per_repeat, **references_per_repeat}.items():
            print(f"  {key} per repeat: {', '.join(_fmt(v, '.3f') for v in values)}")
    print(f"CPU steal per repeat (% of all CPU time, /proc/stat): {', '.join(_fmt(v, '.1f') for v in steal)}")
    settings = {m: settings_for(m, args) for m in modes}
    document = {
        "rows": rows,
        "machine": machine_info(),
        "ratios": tracked,
        "targets": targets,
        "targets_per_repeat": targets_per_repeat,
        "references": REFERENCES,
        "references_per_repeat": references_per_repeat,
        "cpu_steal_percent_per_repeat": steal,
        "settings": {
            "seconds": {m: s.seconds for m, s in settings.items()},
            "batch": {m: s.batch for m, s in settings.items()},
            "steps_per_batch": {m: s.steps_per_batch for m, s in settings.items()},
            "train_epochs": args.train_epochs,
            "train_timed_epochs": f"2..{args.train_epochs}",
            "train_overrides": args.train_override,
            "warmup_s": WARMUP_S,
            "repeats": args.repeats,
            "scenario": SCENARIO,
            "render_window": args.render_window or "markers (SimConfig default)",
            "action": 0.0,
            "mix": 0.5,
        },
    }
    from vbc_trl.store.files import atomic_output

    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with atomic_output(args.out) as tmp:
        tmp.write_text(json.dumps(document, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 1 if any(r.get("error") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
