"""Learners compared over seeds, as their training runs left them on disk.

``find_runs`` collects the runs under the given folders (single runs or Hydra sweeps): each
run's final checkpoint, learner, seed and frames. ``compare_learners`` then

* evaluates every final checkpoint on the held-out starts (robot seeds ``seed + i``) and
  scores it on the training starts (``TRAIN_SEED + i``, the starts the baselines were tuned
  on; the score of ``vbc_trl.evaluation.tuning``: mean cycles, a failure counting twice the
  step limit);
* aggregates each arm (a learner, and its reward when that is not eq. 17 as printed) over its
  seeds: the interquartile mean (IQM, the mean of the middle
  half, as ``rliable`` computes it) of the per-seed mean cycles, success rate and
  fluctuation, with percentile-bootstrap intervals over seeds;
* compares each arm's best seed by training score (never chosen on held-out starts) with
  the tuned adaptive gain on the held-out starts, and with the per-episode oracle on the
  oracle's episodes, paired;
* reads the learning curves from the runs' logs (``eval/cycles_mean`` against frames and
  wall time), for ``vbc_trl.evaluation.plots.plot_learning_curves``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..store.checkpoint_archive import VerifiedArchive
from ..store.options import LEARNER_NAMES
from .result_paths import PathNamer
from .statistics import CONFIDENCE, NUM_RESAMPLES
from .trained_run import final_checkpoint

#: Eq. 17's ``R`` in the paper (the recipes' ``loss.reward_scale``); an arm names another one.
PAPER_REWARD_SCALE = 10.0
#: The per-seed summaries aggregated over seeds: ``summarise``'s keys.
AGGREGATED = ("cycles_mean", "success_rate", "fluctuation_mean", "target_losses")
#: The curve every run logs during training (``eval.every``), and its time axis.
CURVE_METRIC, TIME_METRIC = "eval/cycles_mean", "time/elapsed_s"


@dataclass(frozen=True)
class Run:
    """One training run: its final checkpoint (its path, and the ``VerifiedArchive`` of the
    one read of it that every later use takes) and what it says about the run."""

    run_dir: Path
    checkpoint: Path
    archive: VerifiedArchive = field(repr=False, compare=False)
    learner: str
    seed: int
    frames: int
    scenario: str
    step_cost: float = 0.0
    action: str = ""
    reward_scale: float = PAPER_REWARD_SCALE
    w_fluctuation: float = 0.0

    @property
    def arm(self) -> str:
        """What is aggregated over seeds: the learner, ``residual`` when its action corrects a
        classical controller (``env.action=residual``), and the reward it was trained on where
        that is not eq. 17 as printed: a step cost (``loss.step_cost``), another ``R``
        (``loss.reward_scale``; 0: no shaping, the return counts cycles and losses only), a
        fluctuation weight (``loss.w_fluctuation``)."""
        name = LEARNER_NAMES[self.learner] + (" residual" if self.action == "residual" else "")
        reward = [f"step cost {self.step_cost:g}"] if self.step_cost else []
        if self.reward_scale != PAPER_REWARD_SCALE:
            reward.append(f"R {self.reward_scale:g}")
        if self.w_fluctuation:
            reward.append(f"fluctuation {self.w_fluctuation:g}")
        return f"{name} ({', '.join(reward)})" if reward else name

    @property
    def name(self) -> str:
        return f"{self.arm} seed {self.seed}"


def find_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The runs under ``paths``: every folder holding ``checkpoints/epoch_*.ckpt``, with its
    highest epoch's checkpoint. Raises ``ValueError`` when a path holds none, or when two
    runs of one arm share a seed (a comparison over seeds needs distinct ones)."""
    from ..rl.checkpoint import open_checkpoint, read_checkpoint

    run_dirs: dict[Path, None] = {}
    for path in paths:
        found = sorted({p.parent.parent.resolve() for p in Path(path).rglob("checkpoints/epoch_*.ckpt")})
        if not found:
            raise ValueError(f"{path}: no training run (no checkpoints/epoch_*.ckpt below it)")
        run_dirs.update(dict.fromkeys(found))  # a run below two of the paths counts once
    runs = []
    for run_dir in run_dirs:
        final = final_checkpoint(run_dir)
        archive = open_checkpoint(final)
        info = read_checkpoint(archive)
        env = info["env"]["make_env"]
        runs.append(Run(run_dir, final, archive, info["env"].get("learner", "dspg"), int(info["config"]["seed"]),
                        int(info["progress"]["frames"]), env["scenario"], float(env.get("step_cost", 0.0)),
                        env.get("action", ""), float(env.get("reward_scale", PAPER_REWARD_SCALE)),
                        float(env.get("w_fluctuation", 0.0))))
    seen: dict[tuple[str, int], Path] = {}
    for run in runs:
        other = seen.setdefault((run.arm, run.seed), run.run_dir)
        if other != run.run_dir:
            raise ValueError(f"two {run.arm} runs with seed {run.seed}: {other} and {run.run_dir}")
    return sorted(runs, key=lambda r: (list(LEARNER_NAMES).index(r.learner), r.action == "residual", r.step_cost,
                                       -r.reward_scale, r.w_fluctuation, r.seed))


def iqm(values: Sequence[float]) -> float:
    """The interquartile mean: the mean of the values left after cutting ``floor(n / 4)``
    from each end of the sorted values (``scipy.stats.trim_mean(values, 0.25)``)."""
    x = np.sort(np.asarray(values, dtype=np.float64))
    if x.size == 0:
        return math.nan
    cut = x.size // 4
    return float(x[cut : x.size - cut].mean())


def iqm_interval(values: Sequence[float], seed: int) -> tuple[float, float, float]:
    """The IQM of the per-seed ``values`` and its percentile-bootstrap ``CONFIDENCE``
    interval over seeds (runs resampled with replacement; ``rliable``'s interval for one
    task), reproducible from ``seed``."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    resamples = [iqm(x[rng.integers(0, x.size, x.size)]) for _ in range(NUM_RESAMPLES)]
    tail = 100 * (1 - CONFIDENCE) / 2
    low, high = np.percentile(resamples, [tail, 100 - tail])
    return iqm(x), float(low), float(high)


def aggregate(per_seed: Sequence[Mapping], seed: int) -> dict:
    """Each of ``AGGREGATED`` over the seeds' summaries: ``{key: {iqm, ci_low, ci_high}}``."""
    out = {}
    for key in AGGREGATED:
        value, low, high = iqm_interval([s[key] for s in per_seed], seed)
        out[key] = {"iqm": value, "ci_low": low, "ci_high": high}
    return out


def read_curve(run_dir: Path, metric: str = CURVE_METRIC) -> np.ndarray:
    """``(frames, seconds, value)`` rows of a run's logged ``metric``: its CSV log (TorchRL's
    ``CSVLogger``, ``logs/scalars/<metric>.csv``) joined with the wall time at each frame."""
    def rows(name: str) -> dict[int, float]:
        path = Path(run_dir) / "logs" / "scalars" / f"{name}.csv"
        if not path.is_file():
            return {}
        with path.open(newline="") as file:
            return {int(float(r[0])): float(r[1]) for r in csv.reader(file) if len(r) >= 2 and _number(r[0])}

    values, seconds = rows(metric), rows(TIME_METRIC)
    return np.array([(f, seconds.get(f, math.nan), v) for f, v in sorted(values.items())], dtype=np.float64)


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def learning_curves(runs: Sequence[Run], points: int = 50) -> dict:
    """Per arm, the mean and the band (min to max) over its seeds of ``CURVE_METRIC``, on a
    common grid of frames and of wall-time seconds (each run's curve interpolated)."""
    curves = {}
    for arm in dict.fromkeys(r.arm for r in runs):
        data = [c for c in (read_curve(r.run_dir) for r in runs if r.arm == arm) if len(c) >= 2]
        if not data:
            continue
        entry = {"seeds": len(data)}
        for axis, column in (("frames", 0), ("seconds", 1)):
            usable = [c[np.isfinite(c[:, column]) & np.isfinite(c[:, 2])] for c in data]
            usable = [c for c in usable if len(c) >= 2]
            if not usable:
                continue
            grid = np.linspace(max(c[0, column] for c in usable), min(c[-1, column] for c in usable), points)
            stack = np.array([np.interp(grid, c[:, column], c[:, 2]) for c in usable])
            entry[axis] = {"x": grid.tolist(), "mean": stack.mean(0).tolist(), "low": stack.min(0).tolist(),
                           "high": stack.max(0).tolist()}
        curves[arm] = entry
    return curves


def training_score(records: Sequence, max_steps: int) -> float:
    """The baselines' tuning score of a policy's episodes on the training starts: mean cycles,
    a failure counting ``FAILURE_CYCLES`` times the step limit (lower is better)."""
    from .tuning import FAILURE_CYCLES

    return float(np.mean([r.cycles if r.success else FAILURE_CYCLES * max_steps for r in records]))


def compare_learners(runs: Sequence[Run], *, scenario: str, tuning: Mapping, episodes: int = 50,
                     seed: int = 0, oracle_episodes: int = 10, cache_dir: Path | None = None,
                     progress=None, names: PathNamer | None = None) -> dict:
    """The comparison described in the module doc, as one JSON-ready dict: ``runs`` (each
    run's held-out summary and training score), ``learners`` (the aggregates over seeds, the
    best seed and its paired comparisons), ``baselines`` (the tuned gains' summaries),
    ``oracle``, ``floor`` and ``curves``. Every run must be of ``scenario``. The checkpoints
    and the oracle's cache are named by ``names`` (``result_paths``: relative to the current
    directory, else to the run root ``RUNS``; by default relative to the current directory)."""
    from ..sim.sim_config import SimConfig
    from .compare import floor_summary, reference_method, run_oracle, tuned_names
    from .metrics import convergence_cycles, summarise
    from .report import BOUND
    from .rollouts import evaluate
    from .statistics import paired_difference
    from .tuning import TRAIN_SEED

    names = names or PathNamer()
    wrong = [str(r.run_dir) for r in runs if r.scenario != scenario]
    if wrong:
        raise ValueError(f"runs not trained on {scenario}: {', '.join(wrong)}")
    specs = {r.name: r.archive for r in runs}  # read once by find_runs, each evaluation from that read
    held_out = evaluate(specs, scenario=scenario, features="analytic", episodes=episodes, seed=seed,
                        on_cycles=progress)
    trained = evaluate(specs, scenario=scenario, features="analytic", episodes=episodes, seed=TRAIN_SEED,
                       on_cycles=progress)
    max_steps = SimConfig(scenario=scenario, features="analytic").max_steps
    reference = reference_method(tuning)
    baselines = evaluate(dict(tuned_names(tuning)), scenario=scenario, features="analytic", episodes=episodes,
                         seed=seed, on_cycles=progress)
    oracle, bound = run_oracle(
        scenario=scenario, seed=seed, episodes=episodes, oracle_episodes=oracle_episodes, beam=4,
        cache_dir=cache_dir, starts=None, overrides={"dynamics": "on"}, records=baselines,
        specs=dict(tuned_names(tuning)), learned=[], analytic=True, space="mix_gain", baseline=reference,
    )
    first = held_out[runs[0].name] if runs else baselines[reference]
    floor_row, _ = floor_summary(scenario, np.stack([r.start_pose for r in first]), {"dynamics": "on"}, seed)

    def cycles(records) -> list[float]:
        return [convergence_cycles(r) for r in records]

    per_run = []
    for run in runs:
        per_run.append({"name": run.name, "arm": run.arm, "learner": run.learner, "seed": run.seed,
                        "step_cost": run.step_cost, "frames": run.frames,
                        "checkpoint": names.name(run.checkpoint), "training_score": training_score(trained[run.name], max_steps),
                        "training_success_rate": float(np.mean([r.success for r in trained[run.name]])),
                        "summary": summarise(held_out[run.name], seed=seed)})
    learners = {}
    for arm in dict.fromkeys(r.arm for r in runs):
        mine = [p for p in per_run if p["arm"] == arm]
        best = min(mine, key=lambda p: (p["training_score"], p["seed"]))
        learners[arm] = {
            "seeds": [p["seed"] for p in mine],
            "frames": [p["frames"] for p in mine],
            "aggregate": aggregate([p["summary"] for p in mine], seed),
            "best_seed": best["seed"],
            "best_summary": best["summary"],
            "vs_tuned_adaptive": paired_difference(cycles(held_out[best["name"]]), cycles(baselines[reference]),
                                                   seed=seed),
            "vs_oracle": paired_difference(cycles(held_out[best["name"]][: len(bound)]), cycles(bound), seed=seed),
        }
    return {
        "scenario": scenario, "episodes": episodes, "seed": seed, "train_seed": TRAIN_SEED,
        "runs": per_run, "learners": learners,
        "baselines": {name: summarise(records, seed=seed) for name, records in baselines.items()},
        "reference": reference,
        "oracle": {**oracle, "cache_path": oracle["cache_path"] and names.name(oracle["cache_path"]), "summary": summarise(bound, seed=seed), "method": BOUND,
                   "reference_vs_oracle": paired_difference(cycles(baselines[reference][: len(bound)]),
                                                            cycles(bound), seed=seed)},
        "floor": floor_row,
        "curves": learning_curves(runs),
    }
