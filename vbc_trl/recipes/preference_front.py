"""Trace the cycles-vs-fluctuation front of a preference-conditioned policy and compare its
hypervolume with the classical families' fronts of a ladder.

    python recipes/preference_front.py runs/<run>/checkpoints/epoch_000244.ckpt \
        --ladder docs/results/ladder/hard/results.json --weights 0,1,2,5,10 --out front/

The checkpoint must have been trained with ``env.observation=preference`` (the weight of the
fluctuation term drawn per episode, ``loss.w_fluctuation_max``), on the ladder's scenario. At
each weight of ``--weights`` it runs the ladder's held-out starts (scenario, features,
dynamics, episodes and seed from the ladder's ``results.json``). ``--out DIR`` writes
``results.json`` and ``results.md`` there, as a whole set swapped in
(``vbc_trl.store.files.atomic_folder``); a DIR that holds files is refused unless ``--overwrite``,
and one that cannot take the set (read-only, forbidden, full) before any work. Then the table
is printed (``vbc_trl.runs.cli.show``).
"""

from __future__ import annotations

import sys

from vbc_trl.runs.cli import (
    ArgumentParser,
    check_out_dir,
    command_line,
    fail,
    read_ladder,
    show,
    weights_arg,
    write_result_set,
)


def parse_args(argv):
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint", metavar="CKPT", help="a checkpoint trained with env.observation=preference")
    p.add_argument("--ladder", required=True, metavar="RESULTS.json",
                   help="a ladder's results.json (recipes/evaluate.py --tune-baselines ... --sweep --out)")
    p.add_argument("--weights", type=weights_arg, default=[0.0, 1.0, 2.0, 5.0, 10.0],
                   help="the fluctuation weights to evaluate at (default 0,1,2,5,10)")
    p.add_argument("--out", default=None, metavar="DIR", help="write the result set here (made if missing)")
    p.add_argument("--overwrite", action="store_true", help="with --out: replace the set of a folder that holds files")
    return p.parse_args(argv)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    if args.out:
        check_out_dir(args.out, args.overwrite)
    ladder = read_ladder(args.ladder, "frontier", "a frontier", "evaluate.py --sweep --tune-baselines")
    from vbc_trl.evaluation.preference import markdown, preference_front, write_front
    from vbc_trl.rl.checkpoint import open_checkpoint, read_checkpoint
    from vbc_trl.runs.progress import progress

    try:  # read once: the checks below and every weight's evaluation use this read
        archive = open_checkpoint(args.checkpoint)
        trained = read_checkpoint(archive)["env"]["make_env"]
    except ValueError as err:
        fail(str(err))
    if trained.get("observation") != "preference":
        fail(f"{args.checkpoint}: observation={trained.get('observation')!r}, not a preference-conditioned "
             "policy (train with env.observation=preference)")
    if trained["scenario"] != ladder["config"]["scenario"]:
        fail(f"{args.checkpoint}: trained on {trained['scenario']}, the ladder is on {ladder['config']['scenario']}")
    command = command_line("preference_front", argv)
    with progress(desc=f"{len(args.weights)} weights", unit="cycle", file=sys.stderr) as bar:
        result = preference_front(archive, args.weights, ladder, progress=bar.update)
    wrote = write_result_set(args.out, lambda folder: write_front(result, command, folder)) if args.out else ""
    show(markdown(result, command))
    if wrote:
        show(wrote)
    return 0


if __name__ == "__main__":
    sys.exit(main())
