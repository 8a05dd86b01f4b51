"""Evaluate a trained checkpoint against the fixed-Jacobian baselines on the same starts and noise.

    python recipes/evaluate.py --checkpoint runs/<run>/checkpoints/epoch_001000.ckpt --out results/paper
    python recipes/evaluate.py --checkpoint CKPT --scenario random --sweep --oracle --out results/random
    python recipes/evaluate.py --checkpoint CKPT --starts starts.csv --features analytic --out results/csv
    python recipes/evaluate.py --policy c-jm,d-jm,a-jm --episodes 50 --scenario paper --json out.json

Every method (the learned policy, C-JM, D-JM, A-JM, with ``--sweep`` also ``const:x`` for
x = 0, 0.1, ..., 1) runs all episodes as one batched env built with the same seed, so episode
``i`` has the same start and the same noise under every method (paired). Methods run in
``--workers`` processes (default 2 for rendered features, 1 for analytic).

Prints one row per method: convergence cycles (mean, std, median, bootstrap 95% CI, over the
converged episodes), success rate, target losses, final error, velocity fluctuation,
image-path deviation and camera path length over the straight line; then the learned policy
against each baseline (paired difference in cycles with its CI and the probability of
improvement). With ``--out DIR`` it also writes ``results.json``, ``results.csv``,
``episodes.csv``, ``results.md``, the plots (``fig4``, ``mix``, ``pareto`` with ``--sweep``;
PNG and SVG) and one rendered rollout per method with camera images
(``rollout_<method>.mcap``).

``--starts FILE.csv`` (columns ``x_m,y_m,yaw_deg``) gives one episode per row instead of
``--episodes`` draws; rows from which the target is not visible are skipped and reported.
``--oracle`` adds a clairvoyant bound for any x-policy (``vbc_trl.oracle``: a searched
piecewise-constant x schedule per start, analytic features, the evaluation's noise) on the
first ``--oracle-episodes`` episodes, and the learned policy's share of its gain over A-JM.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shlex
import sys
from pathlib import Path

from vbc_trl.cli import ArgumentParser, fail, int_at_least
from vbc_trl.mix import mix_from_name

FIXED_NAMES = {"c-jm": "C-JM", "d-jm": "D-JM", "a-jm": "A-JM"}
SWEEP = tuple(round(0.1 * k, 1) for k in range(11))
BOUND = "oracle (bound)"


def _fmt(value, spec="{:.1f}"):
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return spec.format(value)


def _ci(s):
    if math.isnan(s["cycles_ci_low"]):
        return "-"
    return f"[{s['cycles_ci_low']:.1f}, {s['cycles_ci_high']:.1f}]"


#: (title, cell) of the per-method table.
COLUMNS = (
    ("method", lambda s: s["method"]),
    ("episodes", lambda s: str(s["episodes"])),
    ("cycles", lambda s: _fmt(s["cycles_mean"])),
    ("std", lambda s: _fmt(s["cycles_std"])),
    ("median", lambda s: _fmt(s["cycles_median"])),
    ("95% CI", _ci),
    ("success", lambda s: _fmt(s["success_rate"], "{:.2f}")),
    ("losses", lambda s: str(s["target_losses"])),
    ("final err px", lambda s: _fmt(s["final_error_mean"], "{:.2f}")),
    ("fluctuation", lambda s: _fmt(s["fluctuation_mean"], "{:.3f}")),
    ("deviation px", lambda s: _fmt(s["deviation_mean"], "{:.2f}")),
    ("path ratio", lambda s: _fmt(s["path_ratio_mean"], "{:.3f}")),
)
#: (title, cell) of the paired comparison table.
PAIRED_COLUMNS = (
    ("method", lambda c: c["method"]),
    ("baseline", lambda c: c["baseline"]),
    ("pairs", lambda c: str(c["pairs"])),
    ("diff cycles", lambda c: _fmt(c["mean"], "{:+.1f}")),
    ("95% CI", lambda c: "-" if math.isnan(c["ci_low"]) else f"[{c['ci_low']:+.1f}, {c['ci_high']:+.1f}]"),
    ("P(improvement)", lambda c: _fmt(c["prob_improvement"], "{:.2f}")),
)


def policy_names(text: str) -> list[str]:
    """An argparse type: comma-separated fixed policy names, each checked (``mix_from_name``)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        try:
            mix_from_name(name)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return names


def parse_args(argv):
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", type=policy_names, default="c-jm,d-jm,a-jm",
                   help="comma-separated fixed policies: c-jm, d-jm, a-jm, const:<x>; empty for none")
    p.add_argument("--checkpoint", action="append", default=[],
                   help="a trained checkpoint to add to the table (repeatable)")
    p.add_argument("--episodes", type=int_at_least(1), default=50)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--starts", default=None, metavar="FILE.csv",
                   help="start poses, columns x_m,y_m,yaw_deg, one episode per row (replaces --episodes)")
    p.add_argument("--features", default="rendered", choices=("rendered", "analytic"))
    p.add_argument("--dynamics", default="on", choices=("on", "off"))
    p.add_argument("--gain", type=float, default=None, help="servo gain phi (default: the checkpoint's, else 0.35)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sweep", action="store_true", help="add constant x = 0, 0.1, ..., 1 (const:x policies)")
    p.add_argument("--oracle", action="store_true", help="add the clairvoyant x-schedule bound (analytic)")
    p.add_argument("--oracle-episodes", type=int_at_least(1), default=10,
                   help="episodes (the first ones) the oracle searches (default 10)")
    p.add_argument("--oracle-beam", type=int_at_least(1), default=4, help="beam width of the oracle search")
    p.add_argument("--oracle-cache", default=None, metavar="DIR",
                   help="oracle cache directory (default ~/.cache/vbc-trl; 'none' for no cache)")
    p.add_argument("--workers", type=int_at_least(1), default=None,
                   help="worker processes for the methods (default: 2 rendered, 1 analytic)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write results.{json,csv,md}, episodes.csv, plots and MCAP rollouts here")
    p.add_argument("--no-mcap", action="store_true", help="with --out: skip the MCAP rollouts")
    p.add_argument("--json", default=None, help="write the summaries to this JSON file")
    return p.parse_args(argv)


def format_table(rows: list[dict], columns=COLUMNS) -> str:
    """A fixed-width text table."""
    cells = [[title for title, _ in columns]] + [[cell(r) for _, cell in columns] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: list[dict], columns=COLUMNS) -> str:
    head = "| " + " | ".join(title for title, _ in columns) + " |"
    rule = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|"
    body = ["| " + " | ".join(cell(r) for _, cell in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "method"


def build_policies(args) -> tuple[dict, dict, list[str], list[str]]:
    """Policy specs by method name, the env overrides they need, the learned methods and the
    baselines; bad names or checkpoints exit with code 2."""
    from vbc_trl.checkpoint import read_checkpoint
    from vbc_trl.evaluation import CHECKPOINT_PREFIX, policy_from_spec
    from vbc_trl.servo import check_gain

    policies, learned, baselines = {}, [], []
    overrides = {"dynamics": args.dynamics}
    for path in args.checkpoint:
        name = f"dspg:{path}" if len(args.checkpoint) > 1 else "VBC-DSPG"
        spec = CHECKPOINT_PREFIX + str(path)
        policy_from_spec(spec)  # fails here, not in a worker
        overrides.setdefault("gain", read_checkpoint(path)["env"]["make_env"]["gain"])
        policies[name] = spec
        learned.append(name)
    for name in args.policy:
        policy_from_spec(name)
        method = FIXED_NAMES.get(name, name)
        policies[method] = name
        baselines.append(method)
    if args.sweep:
        for x in SWEEP:
            policies.setdefault(f"const:{x:g}", f"const:{x:g}")
    if args.gain is not None:
        check_gain(args.gain)
        overrides["gain"] = args.gain
    if not policies:
        fail("no policy to evaluate: give --policy and/or --checkpoint")
    return policies, overrides, learned, baselines


def load_starts(args, overrides):
    """The visible starts of ``--starts`` and the skipped rows; exits 2 on a bad file."""
    import numpy as np

    from vbc_trl.starts import read_starts_csv, split_visible

    rows = read_starts_csv(args.starts)
    visible, skipped = split_visible(rows, args.scenario, **overrides)
    for row in skipped:
        print(f"warning: {args.starts} line {row.line}: start (x={row.x_m:g} m, y={row.y_m:g} m, "
              f"yaw={row.yaw_deg:g} deg) does not see the target: skipped (not visible)", file=sys.stderr)
    if not visible:
        fail(f"{args.starts}: no start sees the target ({len(skipped)} row(s) not visible)")
    return visible, skipped, np.stack([r.pose for r in visible])


def run_oracle(args, overrides, starts, records, learned, episodes):
    """The bound's search result, its records and the learned policies' share of its gain."""
    import tqdm

    from vbc_trl.evaluation import evaluate
    from vbc_trl.oracle import DEFAULT_CACHE_DIR, oracle_records, oracle_search, share_of_gain

    cache = DEFAULT_CACHE_DIR if args.oracle_cache is None else args.oracle_cache
    cache = None if str(cache).lower() == "none" else Path(cache).expanduser()
    count = min(args.oracle_episodes, episodes)
    with tqdm.tqdm(total=count, desc="oracle", unit="start", file=sys.stderr) as bar:
        result = oracle_search(
            scenario=args.scenario, seed=args.seed, episodes=episodes, oracle_episodes=count,
            starts=starts, overrides=overrides, beam=args.oracle_beam, cache_dir=cache,
            progress=bar.update,
        )
    bound = oracle_records(result, scenario=args.scenario, seed=args.seed, episodes=episodes,
                           starts=starts, method=BOUND, **overrides)
    # The share compares like with like: analytic runs of A-JM and the learned policies on the
    # oracle's episodes (reused when the evaluation itself was analytic).
    need = {name: spec for name, spec in [("A-JM", "a-jm")] + [(n, records[n][1]) for n in learned]}
    analytic = {n: records[n][0] for n in need if args.features == "analytic" and n in records}
    missing = {n: s for n, s in need.items() if n not in analytic}
    if missing:
        analytic.update(evaluate(missing, scenario=args.scenario, features="analytic",
                                 episodes=episodes, seed=args.seed, starts=starts, **overrides))
    shares = {n: share_of_gain(analytic[n], analytic["A-JM"], bound, seed=args.seed) for n in learned}
    gain = share_of_gain(analytic["A-JM"], analytic["A-JM"], bound, seed=args.seed)
    return {
        "episodes": count,
        "cached": result["cached"],
        "cache_path": result["cache_path"],
        "search": {"beam": args.oracle_beam, "segment": result["segment"],
                   "segments": len(result["episodes"][0]["schedule"])},
        "per_episode": result["episodes"],
        "gain_over_a_jm": {k: gain[k] for k in gain if k not in ("learned_gain", "share", "learned_cycles")},
        "share_of_gain": shares,
    }, bound


def write_outputs(out: Path, args, argv, results, summaries, comparisons, learned, main_methods,
                  skipped, oracle, bound_summary):
    """results.json/csv/md, episodes.csv, plots and MCAP rollouts under ``out``."""
    from vbc_trl.export_mcap import export_rollout
    from vbc_trl.metrics import episode_metrics
    from vbc_trl.plots import plot_fig4, plot_mix, plot_pareto
    from vbc_trl.records import atomic_output
    from vbc_trl.simulator import CAMERA_HEIGHT

    out.mkdir(parents=True, exist_ok=True)
    command = "python recipes/evaluate.py " + shlex.join(argv)
    files = []
    rows = [dict(s, kind="method") for s in summaries.values()]
    if bound_summary is not None:
        rows.append(dict(bound_summary, kind="bound"))

    episodes = []
    for name, result in results.items():
        for i, record in enumerate(result.records):
            x, y, yaw = record.start_pose
            episodes.append({"episode": i, "start_x_m": x, "start_y_m": y,
                             "start_yaw_deg": math.degrees(yaw), **episode_metrics(record)})
            episodes[-1]["method"] = name
    document = {
        "command": command,
        "config": {"scenario": args.scenario, "features": args.features, "dynamics": args.dynamics,
                   "episodes": len(next(iter(results.values())).records), "seed": args.seed,
                   "starts": args.starts, "gain": args.gain},
        "methods": rows,
        "comparisons": comparisons,
        "skipped_starts": [dict(r.as_dict(), reason="not visible") for r in skipped],
        "oracle": oracle,
        "episodes": episodes,
    }
    with atomic_output(out / "results.json") as tmp:
        tmp.write_text(json.dumps(document, indent=2, default=float))
    keys = ["kind", *summaries[next(iter(summaries))].keys()]
    for path, fields, data in ((out / "results.csv", keys, rows),
                               (out / "episodes.csv", list(episodes[0].keys()), episodes)):
        with atomic_output(path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(data)
    files += ["results.json", "results.csv", "episodes.csv"]

    md = [f"# Evaluation: scenario `{args.scenario}`", "",
          "Produced by:", "", "```", command, "```", "",
          f"features={args.features}, dynamics={args.dynamics}, episodes={document['config']['episodes']}, "
          f"seed={args.seed}; every method ran the same starts with the same noise (paired). "
          "Cycle statistics are over the converged episodes.", "",
          markdown_table(rows), ""]
    if comparisons:
        md += ["## Paired comparison (cycles, learned minus baseline; negative: learned faster)", "",
               markdown_table(comparisons, PAIRED_COLUMNS), ""]
    if oracle is not None:
        g = oracle["gain_over_a_jm"]
        md += ["## Oracle bound", "",
               f"`{BOUND}` is not a method: a clairvoyant piecewise-constant x schedule per start "
               f"({oracle['search']['segments']} segments of {oracle['search']['segment']} cycles, "
               f"beam search over x in 0, 0.1, ..., 1), analytic features, the evaluation's noise, "
               f"on the first {oracle['episodes']} episodes.", "",
               f"Bound's gain over A-JM (analytic): {_fmt(g['bound_gain'])} cycles over {g['pairs']} "
               f"episodes (A-JM {_fmt(g.get('baseline_cycles'))}, bound {_fmt(g.get('bound_cycles'))}).", ""]
        for name, share in oracle["share_of_gain"].items():
            md.append(f"- {name}: gain over A-JM {_fmt(share['learned_gain'])} cycles = "
                      f"{_fmt(share['share'], '{:.0%}') if math.isfinite(share['share']) else '-'} "
                      "of the bound's gain (analytic, same episodes)")
        md.append("")
    if skipped:
        md += ["## Skipped starts", "", "| line | x_m | y_m | yaw_deg | status |", "|---:|---:|---:|---:|---|"]
        md += [f"| {r.line} | {r.x_m:g} | {r.y_m:g} | {r.yaw_deg:g} | not visible |" for r in skipped]
        md.append("")

    # Figures ---------------------------------------------------------------------------------
    first = {name: results[name].records[0] for name in main_methods}
    files += [p.name for p in plot_fig4(first, out)]
    for name in learned:
        base = "mix" if len(learned) == 1 else f"mix_{slug(name)}"
        files += [p.name for p in plot_mix(results[name].records[0], out / base)]
    sweep = {x: summaries[f"const:{x:g}"] for x in SWEEP if f"const:{x:g}" in summaries} if args.sweep else {}
    if sweep:
        files += [p.name for p in plot_pareto({n: summaries[n] for n in main_methods}, sweep, out / "pareto")]
    # MCAP rollouts ---------------------------------------------------------------------------
    for name in main_methods:
        record = results[name].image_record
        if record is not None:
            files.append(export_rollout(record, out / f"rollout_{slug(name)}.mcap",
                                        camera_height=CAMERA_HEIGHT).name)
    md += ["## Files", "", *[f"- `{f}`" for f in files + ["results.md"]], ""]
    with atomic_output(out / "results.md") as tmp:
        tmp.write_text("\n".join(md))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    from vbc_trl.scenarios import load_scenario
    from vbc_trl.starts import StartsFileError

    try:  # the light check first: a bad scenario exits before torch is imported
        load_scenario(args.scenario)
    except ValueError as err:
        fail(str(err))
    import tqdm

    from vbc_trl.evaluation import evaluate_methods, work_units
    from vbc_trl.metrics import convergence_cycles, paired_difference, summarise

    try:
        policies, overrides, learned, baselines = build_policies(args)
        starts, skipped = None, []
        if args.starts:
            _, skipped, starts = load_starts(args, overrides)
        episodes = len(starts) if starts is not None else args.episodes
        workers = args.workers or (min(2, os.cpu_count() or 1) if args.features == "rendered" else 1)
        main_methods = [n for n in policies if n in learned or n in baselines]
        images = main_methods if args.out and not args.no_mcap else []
        total = work_units(len(policies), len(images), **overrides)
        with tqdm.tqdm(total=total, desc=f"{len(policies)} methods x {episodes} episodes",
                       unit="cycle", file=sys.stderr) as bar:
            results = evaluate_methods(
                policies, scenario=args.scenario, features=args.features, episodes=episodes,
                seed=args.seed, starts=starts, on_cycles=bar.update, image_rollouts=images,
                workers=workers, **overrides,
            )
        summaries = {name: summarise(r.records, seed=args.seed) for name, r in results.items()}
        comparisons = []
        for name in learned:
            mine = [convergence_cycles(r) for r in results[name].records]
            for base in baselines:
                theirs = [convergence_cycles(r) for r in results[base].records]
                comparisons.append({"method": name, "baseline": base,
                                    **paired_difference(mine, theirs, seed=args.seed)})
        oracle, bound_summary = None, None
        if args.oracle:
            records = {n: (results[n].records, policies[n]) for n in results}
            oracle, bound = run_oracle(args, overrides, starts, records, learned, episodes)
            bound_summary = summarise(bound, seed=args.seed)
            bound_summary["method"] = f"{BOUND}: first {oracle['episodes']} episodes, analytic"
    except (ValueError, StartsFileError) as err:
        fail(str(err))

    print(f"scenario={args.scenario} features={args.features} dynamics={args.dynamics} "
          f"episodes={episodes} seed={args.seed}")
    rows = list(summaries.values()) + ([bound_summary] if bound_summary else [])
    print(format_table(rows))
    if comparisons:
        print()
        print(format_table(comparisons, PAIRED_COLUMNS))
    if oracle is not None:
        g = oracle["gain_over_a_jm"]
        print(f"\n{BOUND}: analytic, first {oracle['episodes']} episodes"
              f"{' (cached)' if oracle['cached'] else ''}; gain over A-JM {_fmt(g['bound_gain'])} cycles")
        for name, share in oracle["share_of_gain"].items():
            print(f"  {name}: gain over A-JM {_fmt(share['learned_gain'])} cycles, share of the bound's gain "
                  f"{_fmt(share['share'], '{:.0%}')}")
    if skipped:
        print(f"\nskipped (not visible): {', '.join(f'line {r.line}' for r in skipped)}")
    if args.out:
        write_outputs(Path(args.out), args, argv, results, summaries, comparisons, learned,
                      main_methods, skipped, oracle, bound_summary)
        print(f"\nwrote {args.out}/results.md, results.json, results.csv and plots")
    if args.json:
        from vbc_trl.records import atomic_output

        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps({"args": vars(args), "methods": list(summaries.values()),
                                       "comparisons": comparisons}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
