"""Evaluate checkpoints and classical controllers on the same starts and noise.

    vbc-evaluate --run runs/<run> --episodes 50 --out results/run    # as the run was trained
    python recipes/evaluate.py --checkpoint runs/<run>/checkpoints/epoch_001000.ckpt --out results/paper
    python recipes/evaluate.py --checkpoint CKPT --scenario random --sweep --oracle --out results/random
    python recipes/evaluate.py --policy c-jm,d-jm,a-jm --episodes 50 --scenario paper --json out.json
    python recipes/evaluate.py --scenario hard --features analytic --tune-baselines tuned.json --floor --oracle

Every method (a checkpoint through the TorchRL env; a classical controller
``MIX[@GAIN][+seq:MU]`` through the numpy loop) runs all episodes from the same seed, so
episode ``i`` has the same start and noise under every method (paired); in ``--workers``
processes (default 2 for rendered features, 1 for analytic).

The settings have the names of training's config keys: ``--scenario``, ``--features``,
``--gain`` and ``--dynamics`` are ``env.*``, ``--seed`` is ``seed``, ``--episodes`` is
``eval.episodes``. ``--run`` takes them from a training run (``env.*`` of its config) and
evaluates its final checkpoint; a flag given overrides the run. A run that has not finished
(its ``state.json``, ``vbc_trl.runs.run_state``: running, died, interrupted or failed) is refused
in one line unless ``--allow-incomplete``, which evaluates its last checkpoint and says so.
Without ``--run`` they default
to training's own evaluation (``config/common.yaml``: ``eval.scenario``, ``eval.features``,
``env.dynamics``), and the gain to the first checkpoint's, else the scenario's.

Prints one row per method (convergence cycles with a bootstrap 95% CI over the converged
episodes, success, losses, final error, fluctuation, border margin, image and camera paths)
and the paired differences in cycles: each checkpoint against each baseline or, with
``--tune-baselines``, every method against the tuned adaptive gain. ``--out DIR`` also writes
``results.{json,csv,md}``, ``episodes.csv``, the plots (``fig4``, ``mix``, ``pareto`` with
``--sweep``; PNG and SVG) and one rendered rollout per method (``rollout_<method>.mcap``):
a whole set, written beside DIR and swapped in (``vbc_trl.store.files.atomic_folder``; inside DIR
when DIR is a mount point), so DIR holds the previous set or the new one, never a mix. A DIR
that holds files is refused (one line, exit 2) unless ``--overwrite``, and so is a DIR or a
``--json`` folder that cannot take the set (read-only, forbidden, or with less room than
``set_size`` estimates), before any work; a ``--tune-baselines`` file inside DIR is part of
the set (read from the set it replaces, or, with ``--retune`` or missing, tuned into the new
one). ``--json FILE`` is one file, replaced whole (atomically), holding the document of
``results.json`` (``vbc_trl.evaluation.report.Report.document``, one schema with its
``schema_version``: every method's row, the oracle's bound and the floor included;
``docs/result_schema.md``). The set and the JSON file are written whole before the tables are
printed (``vbc_trl.runs.cli.show``: a closed stdout or a narrow encoding loses nothing).

Each checkpoint is read once and verified (with ``--require-signature``, its signature too)
before any use; what the evaluation uses of it comes from that read. The results name no
absolute path of the machine (``vbc_trl.evaluation.result_paths``): a path below the current
directory relative to it, one below the run root (the deepest folder holding the runs of
``--run`` and ``--checkpoint``) as ``RUNS/...``.

``--starts FILE.csv`` (columns ``x_m,y_m,yaw_deg``) gives one episode per row; rows that do not
see the target are skipped and reported. ``--oracle`` adds a clairvoyant bound on the first
``--oracle-episodes`` (a searched piecewise-constant schedule of x, or of x and the gain, per
start; ``vbc_trl.evaluation.oracle``); ``--floor`` the time-optimal floor.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.evaluation.trained_run import RUN_SETTINGS, read_run
from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.runs.cli import (
    ArgumentParser,
    add_incomplete_flag,
    add_signature_flags,
    check_out_dir,
    check_run_finished,
    check_writable,
    command_line,
    fail,
    int_at_least,
    result_folder,
    show,
)
from vbc_trl.store import options
from vbc_trl.store.options import DYNAMICS_SWITCHES, FEATURE_MODES, dynamics_switch, scenario_names


def policy_names(text: str) -> list[str]:
    """An argparse type: comma-separated classical controller names, each checked
    (``controller_from_name``)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        try:
            controller_from_name(name)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return names


def training_defaults() -> dict:
    """The settings of an evaluation without ``--run`` or a flag: training's own evaluation
    (``config/common.yaml``: ``eval.scenario``, ``eval.features``, ``env.dynamics``); the
    gain ``None`` (the first checkpoint's, else the scenario's)."""
    from omegaconf import OmegaConf

    common = OmegaConf.load(Path(CONFIG_DIR) / "common.yaml")
    return {"scenario": str(common.eval.scenario), "features": str(common.eval.features),
            "gain": None, "dynamics": dynamics_switch(common.env.dynamics)}


def make_parser(defaults: dict) -> ArgumentParser:
    """The flags, each with its help; ``defaults`` are ``training_defaults()``."""
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, metavar="RUN",
                   help="a training run's directory (its final checkpoint is evaluated) or one of its "
                        "checkpoints: --scenario, --features, --gain and --dynamics default to the "
                        "run's env.* values")
    p.add_argument("--policy", type=policy_names, default="c-jm,d-jm,a-jm",
                   help="comma-separated classical controllers MIX[@GAIN][+seq:MU]: MIX c-jm, d-jm, "
                        "a-jm or const:<x>; GAIN a number or adaptive:L0:LINF:SLOPE (e.g. "
                        "c-jm@adaptive:4:0.4:30+seq:4); empty for none (default c-jm,d-jm,a-jm)")
    p.add_argument("--checkpoint", action="append", default=[],
                   help="a trained checkpoint to add to the table (repeatable)")
    p.add_argument("--episodes", type=int_at_least(1), default=50,
                   help="held-out episodes per method, robot i seeded seed + i (default 50)")
    p.add_argument("--scenario", default=None,
                   help=f"env.scenario: {', '.join(scenario_names())} or a .yaml path (default: the "
                        f"run's, else {defaults['scenario']}, training's eval.scenario)")
    p.add_argument("--starts", default=None, metavar="FILE.csv",
                   help="start poses, columns x_m,y_m,yaw_deg, one episode per row (replaces --episodes)")
    p.add_argument("--features", default=None, choices=FEATURE_MODES,
                   help=f"env.features: {' or '.join(FEATURE_MODES)} (default: the run's, else "
                        f"{defaults['features']}, training's eval.features)")
    p.add_argument("--dynamics", default=None, choices=DYNAMICS_SWITCHES,
                   help=f"env.dynamics: the scenario's limits, latency, noise and slip, on or off "
                        f"(default: the run's, else {defaults['dynamics']})")
    p.add_argument("--gain", type=float, default=None,
                   help="env.gain: the servo gain lambda, 1/s (default: the run's, else the first "
                        "checkpoint's, else the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts and the noise (default 0)")
    p.add_argument("--sweep", action="store_true", help="add the frontier's families: constant x = 0, 0.1, "
                   "..., 1, constant gains and adaptive gains (vbc_trl.evaluation.compare.sweep_families)")
    p.add_argument("--oracle", action="store_true", help="add the clairvoyant schedule bound (analytic features)")
    p.add_argument("--oracle-episodes", type=int_at_least(1), default=10,
                   help="episodes (the first ones) the oracle searches (default 10)")
    p.add_argument("--oracle-beam", type=int_at_least(1), default=4,
                   help="beam width of the oracle search (default 4)")
    p.add_argument("--oracle-space", choices=("mix", "mix_gain"), default=None,
                   help="what the oracle schedules: the mix, or the mix and the gain (default: mix_gain "
                        "when a tuning file or a controller with @GAIN is evaluated, else mix)")
    p.add_argument("--oracle-cache", default=None, metavar="DIR",
                   help="oracle cache directory (default ~/.cache/vbc-trl; 'none' for no cache)")
    p.add_argument("--tune-baselines", default=None, metavar="FILE.json",
                   help="add the best constant and adaptive gains tuned on training starts (read from "
                        "FILE, or tuned and written there first); every method is compared with the "
                        "tuned adaptive gain")
    p.add_argument("--retune", action="store_true",
                   help="with --tune-baselines: tune anew even if FILE exists, and replace it")
    p.add_argument("--tune-episodes", type=int_at_least(1), default=50,
                   help="training starts of a new tuning (default 50)")
    p.add_argument("--floor", action="store_true", help="add the time-optimal floor (vbc_trl.evaluation.floor)")
    p.add_argument("--workers", type=int_at_least(1), default=None,
                   help="worker processes for the methods (default: 2 rendered, 1 analytic)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write results.{json,csv,md}, episodes.csv, plots and MCAP rollouts here")
    p.add_argument("--overwrite", action="store_true",
                   help="with --out: replace the result set of a folder that holds files (the new set is "
                        "written beside it and swapped in whole)")
    p.add_argument("--no-mcap", action="store_true", help="with --out: skip the MCAP rollouts")
    p.add_argument("--json", default=None, metavar="FILE.json",
                   help="write the document of --out's results.json (every method's row, the bound and the "
                        "floor included; docs/result_schema.md) to this file (replaced whole if it exists)")
    add_signature_flags(p)
    add_incomplete_flag(p, "with --run: evaluate")
    return p


def parse_args(argv):
    """The flags of ``argv``, the settings left out taken from ``--run``, else from
    ``training_defaults()``; every checkpoint read once and verified (with
    ``--require-signature``, its signature too) into ``args.archives``, which the evaluation
    uses, so no checkpoint file is read twice; bad input is one line and exit 2."""
    from vbc_trl.store.checkpoint_archive import read_verified

    defaults = training_defaults()
    args = make_parser(defaults).parse_args(argv)
    if args.retune and not args.tune_baselines:
        fail("--retune needs --tune-baselines FILE.json: the tuning file to make anew")
    try:
        key = options.required_key(args.signing_key, args.require_signature, ("--signing-key", "--require-signature"))
        run = read_run(args.run, key) if args.run else None
        archives = [read_verified(path, key=key) for path in args.checkpoint]
        if run:
            archives.insert(0, run.archive or read_verified(run.checkpoint, key=key))
    except ValueError as err:  # a bad key, not a run, a refused checkpoint, a config without the settings
        fail(str(err))
    given = run.settings if run else defaults
    for key_name in RUN_SETTINGS:
        if getattr(args, key_name) is None:
            setattr(args, key_name, given[key_name])
    if run and Path(args.run).is_dir():
        check_run_finished(args.run, run.checkpoint, args.allow_incomplete, f"--run {args.run}")
    if run:
        args.checkpoint = [str(run.checkpoint), *args.checkpoint]
    args.archives = archives
    return args


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    from vbc_trl.sim.scenarios import load_scenario

    try:  # the light check first: a bad scenario exits before torch is imported
        load_scenario(args.scenario)
    except ValueError as err:
        fail(str(err))
    if args.out:
        check_out_dir(args.out, args.overwrite, size=set_size(args))
    if args.json:
        check_writable(args.json, "--json")
    from vbc_trl.evaluation.report import report_json, write_report
    from vbc_trl.store.files import atomic_output

    with result_folder(args.out) as staging:
        report = evaluate(args, argv, staging)
        if staging is not None:
            write_report(report, staging)
    if args.json:
        with result_folder(None), atomic_output(args.json) as tmp:
            tmp.write_text(report_json(report))
    show(report.text())
    if args.out:
        show(f"\nwrote {args.out}/results.md, results.json, results.csv and plots")
    return 0


def set_size(args) -> int:
    """About how many bytes the result set of ``args`` takes (``estimated_set_bytes``): an
    MCAP rollout per checkpoint, classical controller and tuned baseline (none with
    ``--no-mcap``) of at most the scenario's ``max_steps`` frames, fig4, a mix figure per
    checkpoint and the Pareto figure of ``--sweep``, and a row per episode of every method."""
    from vbc_trl.evaluation.compare import sweep_families
    from vbc_trl.evaluation.report import estimated_set_bytes
    from vbc_trl.sim.sim_config import SimConfig

    main_methods = len(args.checkpoint) + len(args.policy) + (2 if args.tune_baselines else 0)
    swept = sum(len(family) for family in sweep_families().values()) if args.sweep else 0
    try:
        episodes = sum(1 for _ in open(args.starts, "rb")) if args.starts else args.episodes
    except OSError as err:
        fail(f"--starts {args.starts}: unreadable ({err.strerror})")
    sim = SimConfig(scenario=args.scenario, features="analytic")
    return estimated_set_bytes(methods=main_methods + swept + 2, episodes=episodes,  # + the bound, the floor
                               rollouts=0 if args.no_mcap else main_methods,
                               figures=1 + len(args.checkpoint) + int(args.sweep),
                               max_steps=int(sim.max_steps), image_size=(sim.width, sim.height))


def file_of_the_set(path: str, out: str | None, staging: Path | None, *, carry: bool) -> Path:
    """Where a file the evaluation reads or makes goes: ``path`` itself, or, when it lies
    inside ``--out``, its place in the set being written, copied there from the set it
    replaces when ``carry`` and it exists. A tuning file kept beside the results
    (``scripts/make_results.sh``) is so part of the set, swapped in with the results it
    describes, and the set it replaces keeps its own until then."""
    if staging is None:
        return Path(path)
    try:
        inside = Path(path).resolve().relative_to(Path(out).resolve())
    except ValueError:
        return Path(path)
    staged = staging / inside
    if carry and Path(path).is_file():
        staged.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, staged)
    return staged


def evaluate(args, argv: list[str], staging: Path | None):
    """Run every method of ``args`` and return the ``Report``; ``staging`` is the folder the
    result set of ``--out`` is being written to (``None`` without ``--out``)."""
    import numpy as np

    from vbc_trl.evaluation.compare import (
        env_overrides,
        evaluation_starts,
        floor_summary,
        load_or_tune,
        method_specs,
        paired_comparisons,
        reference_method,
        run_oracle,
    )
    from vbc_trl.evaluation.metrics import summarise
    from vbc_trl.evaluation.oracle import DEFAULT_CACHE_DIR
    from vbc_trl.evaluation.report import BOUND, Report
    from vbc_trl.evaluation.result_paths import PathNamer, run_root
    from vbc_trl.evaluation.rollouts import evaluate_methods, work_units
    from vbc_trl.runs.progress import progress

    names = PathNamer(runs=run_root(args.checkpoint))  # how the results name paths
    try:
        overrides = env_overrides(args.archives, args.gain, args.dynamics)
        tuning = None
        if args.tune_baselines:
            tuning = load_or_tune(file_of_the_set(args.tune_baselines, args.out, staging, carry=not args.retune),
                                  scenario=args.scenario, overrides=overrides, episodes=args.tune_episodes,
                                  seed=args.seed, log=lambda line: print(line, file=sys.stderr),
                                  retune=args.retune)
        specs, learned, baselines, sweep = method_specs(args.archives, args.policy, sweep=args.sweep,
                                                        tuning=tuning, name_path=names.name)
        if not specs:
            fail("no policy to evaluate: give --policy and/or --checkpoint")
        starts, skipped = evaluation_starts(args.starts, args.scenario, args.seed)
        for row in skipped:
            print(f"warning: {args.starts} line {row.line}: start (x={row.x_m:g} m, y={row.y_m:g} m, "
                  f"yaw={row.yaw_deg:g} deg) does not see the target: skipped (not visible)", file=sys.stderr)
        episodes = len(starts) if starts is not None else args.episodes
        workers = args.workers or (min(2, os.cpu_count() or 1) if args.features == "rendered" else 1)
        main_methods = [n for n in specs if n in learned or n in baselines]
        images = main_methods if args.out and not args.no_mcap else []
        with progress(total=work_units(len(specs), len(images), args.scenario, **overrides), unit="cycle",
                      desc=f"{len(specs)} methods x {episodes} episodes", file=sys.stderr) as bar:
            results = evaluate_methods(
                specs, scenario=args.scenario, features=args.features, episodes=episodes,
                seed=args.seed, starts=starts, on_cycles=bar.update, image_rollouts=images,
                workers=workers, **overrides,
            )
        summaries = {name: summarise(r.records, seed=args.seed) for name, r in results.items()}
        oracle, bound_summary, bound = None, None, None
        if args.oracle:
            cache = DEFAULT_CACHE_DIR if args.oracle_cache is None else args.oracle_cache
            cache = None if str(cache).lower() == "none" else Path(cache).expanduser()
            count = min(args.oracle_episodes, episodes)
            with progress(total=count, desc="oracle", unit="start", file=sys.stderr) as bar:
                oracle, bound = run_oracle(
                    scenario=args.scenario, seed=args.seed, episodes=episodes,
                    oracle_episodes=count, beam=args.oracle_beam, cache_dir=cache, starts=starts,
                    overrides=overrides, records={n: r.records for n, r in results.items()},
                    specs=specs, learned=learned, analytic=args.features == "analytic",
                    space=args.oracle_space or ("mix_gain" if tuning or any("@" in n for n in args.policy) else "mix"),
                    baseline=reference_method(tuning) or "A-JM", progress=bar.update,
                )
            bound_summary = summarise(bound, seed=args.seed)
            bound_summary["method"] = f"{BOUND}: first {oracle['episodes']} episodes, analytic"
        floor_row, floor = None, None
        if args.floor:
            first = next(iter(results.values())).records
            floor_row, floor = floor_summary(args.scenario, np.stack([r.start_pose for r in first]),
                                             overrides, args.seed)
    except ValueError as err:  # bad names, checkpoints, start files, tuning files and option values
        fail(str(err))

    if oracle is not None and oracle["cache_path"] is not None:
        oracle["cache_path"] = names.name(oracle["cache_path"])
    return Report(
        command=command_line("evaluate", names.arguments(argv)),
        config={"scenario": args.scenario, "features": args.features, "dynamics": args.dynamics,
                "episodes": episodes, "seed": args.seed, "gain": args.gain,
                **{key: None if path is None else names.name(path) for key, path in (("starts", args.starts),
                                                                                   ("run", args.run))},
                "checkpoints": [names.name(path) for path in args.checkpoint]},
        results=results, summaries=summaries,
        comparisons=paired_comparisons(results, learned, baselines, args.seed, reference_method(tuning),
                                       extra={BOUND: bound} if bound else None),
        learned=learned, main_methods=main_methods, sweep=sweep, skipped=skipped, oracle=oracle,
        bound_summary=bound_summary, floor_summary=floor_row, floor=floor, tuning=tuning,
    )


if __name__ == "__main__":
    sys.exit(main())
