"""Compare learners over seeds, from the runs their recipes left on disk.

    python recipes/compare_learners.py runs/ppo_hard_sweep_<time> runs/reinforce_hard_sweep_<time> \
        --tune-baselines docs/results/ladder/hard/tuned.json --out docs/learners/hard

Every run below the given folders (single runs or ``-m`` sweeps) is found by its checkpoints
and its final checkpoint evaluated on ``--episodes`` held-out starts (analytic features) and
scored on the training starts. A run that has not finished (its ``state.json``: running, died,
interrupted or failed) is refused in one line unless ``--allow-incomplete``. Each learner's seeds are aggregated by the interquartile mean
with bootstrap intervals over seeds, and its best seed by training score is compared (paired)
with the tuned adaptive gain of ``--tune-baselines`` and with the per-episode oracle. ``--out
DIR`` writes ``results.json``, ``results.md`` and ``curves.png``/``.svg`` (cycles during
training against frames and wall time, mean and band over seeds), as a whole set swapped in
(``vbc_trl.store.files.atomic_folder``; the folders inside DIR, other sets, are kept); a DIR that
holds files is refused unless ``--overwrite``, and one that cannot take the set (read-only,
forbidden, full) before any work. Then the tables are printed (``vbc_trl.runs.cli.show``).

The files name no absolute path of the machine (``vbc_trl.evaluation.result_paths``): a path
below the current directory relative to it, one below the run root (the deepest folder
holding every RUNS folder given) as ``RUNS/...``; ``docs/result_schema.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from vbc_trl.runs.cli import (
    ArgumentParser,
    add_incomplete_flag,
    check_out_dir,
    check_run_finished,
    command_line,
    fail,
    int_at_least,
    show,
    write_result_set,
)


def parse_args(argv):
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", metavar="RUNS", help="run or sweep folders of the recipes")
    p.add_argument("--tune-baselines", required=True, metavar="FILE.json",
                   help="the tuned baselines (read, or tuned on the training starts and written there first)")
    p.add_argument("--episodes", type=int_at_least(1), default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--oracle-episodes", type=int_at_least(1), default=10)
    p.add_argument("--oracle-cache", default=None, metavar="DIR",
                   help="oracle cache directory (default ~/.cache/vbc-trl; 'none' for no cache)")
    p.add_argument("--out", default=None, metavar="DIR", help="write the result set here (made if missing)")
    p.add_argument("--overwrite", action="store_true", help="with --out: replace the set of a folder that holds files")
    add_incomplete_flag(p, "compare")
    return p.parse_args(argv)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.out:
        check_out_dir(args.out, args.overwrite)
    from vbc_trl.evaluation.compare import load_or_tune
    from vbc_trl.evaluation.oracle import DEFAULT_CACHE_DIR
    from vbc_trl.evaluation.result_paths import PathNamer, run_root
    from vbc_trl.evaluation.sweeps import compare_learners, find_runs
    from vbc_trl.evaluation.sweeps_report import markdown, write_comparison
    from vbc_trl.runs.progress import progress

    names = PathNamer(runs=run_root(args.runs))
    command = command_line("compare_learners", names.arguments(argv))
    try:
        runs = find_runs(args.runs)
        for run in runs:
            check_run_finished(run.run_dir, run.checkpoint, args.allow_incomplete, str(run.run_dir))
        scenarios = sorted({r.scenario for r in runs})
        if len(scenarios) != 1:
            fail(f"the runs were trained on several scenarios ({', '.join(scenarios)}): compare one at a time")
        tuning = load_or_tune(args.tune_baselines, scenario=scenarios[0], overrides={"dynamics": "on"},
                              episodes=args.episodes, seed=args.seed, log=lambda line: print(line, file=sys.stderr))
        cache = DEFAULT_CACHE_DIR if args.oracle_cache is None else args.oracle_cache
        cache = None if str(cache).lower() == "none" else Path(cache).expanduser()
        with progress(desc=f"{len(runs)} runs", unit="cycle", file=sys.stderr) as bar:
            result = compare_learners(runs, scenario=scenarios[0], tuning=tuning, episodes=args.episodes,
                                      seed=args.seed, oracle_episodes=args.oracle_episodes, cache_dir=cache,
                                      progress=bar.update, names=names)
    except ValueError as err:  # no runs, duplicate seeds, an unreadable checkpoint or tuning file
        fail(str(err))
    wrote = write_result_set(args.out, lambda folder: write_comparison(result, command, folder)) if args.out else ""
    show(markdown(result, command))
    if wrote:
        show(wrote)
    return 0


if __name__ == "__main__":
    sys.exit(main())
