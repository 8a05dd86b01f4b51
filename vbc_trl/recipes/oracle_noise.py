"""How much of a ladder's per-episode oracle is its knowledge of the noise: its schedules
replayed from their own starts under other draws of the noise, beside its baseline and the
schedules that know the start but not the noise.

    python recipes/oracle_noise.py --ladder docs/results/ladder/visp_random/results.json --draws 20 --blind-draws 16

The oracle of a ladder (``recipes/evaluate.py --tune-baselines ... --sweep``) is, per start,
the schedule that converges fastest on that start *and that noise*. This replays each found
schedule with its own noise (checked to give the searched cycles) and with ``--draws`` other
draws of every noise stream (``vbc_trl.evaluation.oracle_noise.replay_with_other_noise``), and the
ladder's baseline (the tuned adaptive gain) on the same episodes, and prints the mean cycles
to success of each. With ``--blind-draws D`` it also searches, per start, the schedule of the
oracle's space that is fastest on average over D other draws of the noise
(``noise_blind_schedules``; minutes, not seconds) and replays it the same way: a policy that
cannot see the noise is measured against the rows of other draws.
"""

from __future__ import annotations

import sys

from vbc_trl.runs.cli import ArgumentParser, command_line, fail, int_at_least, read_ladder, show


def parse_args(argv):
    p = ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ladder", required=True, metavar="RESULTS.json",
                   help="a ladder's results.json with an oracle (recipes/evaluate.py --tune-baselines ... --sweep --out)")
    p.add_argument("--draws", type=int_at_least(1), default=5, help="other noise draws per start (default 5)")
    p.add_argument("--blind-draws", type=int_at_least(0), default=0,
                   help="also search noise-blind schedules over this many draws per start (default 0: none)")
    return p.parse_args(argv)


def markdown(result: dict, scenario: str, command: str, blind_draws: int = 0) -> str:
    import numpy as np

    from vbc_trl.evaluation.statistics import paired_difference

    def cell(cycles) -> str:
        cycles = np.asarray(cycles, dtype=np.float64)
        lost = int(np.isnan(cycles).sum())
        return f"{np.nanmean(cycles):.1f}" + (f" ({lost} not converged)" if lost else "")

    def difference(a, b) -> str:
        d = paired_difference(np.ravel(a), np.ravel(b), seed=0)
        return f"{d['mean']:+.1f} [{d['ci_low']:+.1f}, {d['ci_high']:+.1f}]"

    n, draws = len(result["episodes"]), len(result["seeds"])
    names = [name for name in ("oracle", "noise_blind", "baseline") if f"{name}_own" in result]
    titles = {"oracle": "the oracle's schedules", "noise_blind": f"noise-blind schedules ({blind_draws} draws)",
              "baseline": result["baseline"]}
    return "\n".join([
        f"# The oracle under other noise on `{scenario}`", "", "Command:", "", f"    {command}", "",
        f"Mean cycles to success over the oracle's {n} starts; other noise: {draws} draws per start "
        f"({n * draws} episodes).", "",
        "| noise | " + " | ".join(titles[name] for name in names) + " |", "|---|" + "---:|" * len(names),
        "| the oracle's own (searched on) | " + " | ".join(cell(result[f"{name}_own"]) for name in names) + " |",
        "| other draws | " + " | ".join(cell(result[f"{name}_other"]) for name in names) + " |",
        "| other draws, paired difference from the baseline | "
        + " | ".join(difference(result[f"{name}_other"], result["baseline_other"]) for name in names[:-1]) + " | - |",
        "", f"Paired: the mean of (schedule - baseline) over the episodes both converged on, its 95% bootstrap "
        f"interval over those episodes (they come from {n} starts only, so it understates the spread over "
        "starts).", ""])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse_args(argv)
    ladder = read_ladder(args.ladder, "oracle", "an oracle", "evaluate.py --tune-baselines ... --sweep")
    if not ladder["oracle"].get("per_episode"):
        fail(f"--ladder {args.ladder}: its oracle holds no schedules")
    from vbc_trl.evaluation.oracle_noise import noise_blind_schedules, replay_with_other_noise
    from vbc_trl.runs.progress import progress

    config, oracle = ladder["config"], ladder["oracle"]
    baseline = oracle["baseline"].removeprefix("tuned ")
    overrides = {"dynamics": config["dynamics"]} | ({"gain": config["gain"]} if config.get("gain") else {})
    gain_range = tuple((ladder.get("tuning") or {}).get("gain_range", (0.05, 8.0)))
    try:
        schedules = {}
        if args.blind_draws:
            with progress(total=len(oracle["per_episode"]), desc="noise-blind search", unit="start",
                          file=sys.stderr) as bar:
                schedules["noise_blind"] = noise_blind_schedules(
                    oracle, scenario=config["scenario"], baseline=baseline, draws=args.blind_draws,
                    overrides=overrides, gain_range=gain_range, progress=bar.update)
        result = replay_with_other_noise(oracle, scenario=config["scenario"], baseline=baseline,
                                         draws=args.draws, overrides=overrides, schedules=schedules)
    except (RuntimeError, ValueError) as err:
        fail(f"--ladder {args.ladder}: {err}")
    show(markdown(result, config["scenario"], command_line("oracle_noise", argv), args.blind_draws))
    return 0


if __name__ == "__main__":
    sys.exit(main())
