"""An evaluation as ``recipes/evaluate.py`` runs it: the methods by name (with the tuned
baselines of a tuning file), their paired comparisons, the time-optimal floor, and the oracle
bound with the learned policies' share of its gain."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..store.options import LEARNER_NAMES, MIX_GRID
from .report import BOUND

#: Method names of the paper's fixed Jacobians.
FIXED_NAMES = {"c-jm": "C-JM", "d-jm": "D-JM", "a-jm": "A-JM"}
#: The method names of a tuning file's baselines: ``TUNED + <controller name>``.
TUNED = "tuned "


def tuned_names(tuning: Mapping) -> dict[str, str]:
    """``{method: controller name}`` of a tuning file's best constant and best adaptive gain."""
    return {TUNED + tuning[f"best_{f}"]["name"]: tuning[f"best_{f}"]["name"] for f in ("constant", "adaptive")}


def reference_method(tuning: Mapping | None) -> str | None:
    """The method every other is compared with when a tuning file is given: the tuned
    adaptive gain."""
    return None if tuning is None else TUNED + tuning["best_adaptive"]["name"]


def learned_name(checkpoint) -> str:
    """The method name of a checkpoint's policy (a path or a ``VerifiedArchive``): its
    learner's (``options.LEARNER_NAMES``; ``VBC-DSPG`` for DSPG, the paper's name)."""
    from ..rl.checkpoint import read_checkpoint

    return LEARNER_NAMES[read_checkpoint(checkpoint)["env"].get("learner", "dspg")]


def method_specs(checkpoints: Sequence, policy_names: Sequence[str], *, sweep: bool,
                 tuning: Mapping | None = None, name_path: Callable[[Path], str] = str,
                 ) -> tuple[dict[str, object], list[str], list[str], dict[str, dict[str, str]]]:
    """``(specs, learned, baselines, sweep)``: the policy spec of every method by name
    (``rollouts.policy_from_spec``: a checkpoint's is its ``VerifiedArchive``, read once here
    from a path, or handed on as given, so that evaluating it reads no file again), the
    learned and the baseline methods (with the tuned baselines of ``tuning``), and the
    constant-x sweep's methods by ``x``. Several checkpoints are told apart by their paths,
    as ``name_path`` names them (``result_paths.PathNamer.name`` in a report). Raises
    ``ValueError`` on a bad name or checkpoint. The sweep is ``{family: {label: method}}``
    (``sweep_families``)."""
    from ..rl.checkpoint import open_checkpoint
    from .rollouts import policy_from_spec

    specs, learned, baselines = {}, [], []
    for checkpoint in checkpoints:
        archive = open_checkpoint(checkpoint)
        policy_from_spec(archive)  # fails here, not in a worker
        name = learned_name(archive)
        name = f"{name}:{name_path(archive.path)}" if len(checkpoints) > 1 else name
        specs[name] = archive
        learned.append(name)
    for name in policy_names:
        policy_from_spec(name)
        method = FIXED_NAMES.get(name, name)
        specs[method] = name
        baselines.append(method)
    for method, name in (tuned_names(tuning) if tuning is not None else {}).items():
        policy_from_spec(name)
        specs[method] = name
        baselines.append(method)
    families = sweep_families(tuning) if sweep else {}
    for members in families.values():
        for method in members.values():
            specs.setdefault(method, method)
    return specs, learned, baselines, families


#: The sweep's constant gains and adaptive gains ``(L0, LINF, SLOPE)``.
SWEEP_GAINS = (0.1, 0.2, 0.35, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0)
SWEEP_ADAPTIVE = tuple((l0, linf, slope) for l0 in (2.0, 4.0, 8.0) for linf in (0.2, 1.0)
                       for slope in (10.0, 40.0) if linf < l0)


def sweep_families(tuning: Mapping | None = None) -> dict[str, dict[str, str]]:
    """The families of the frontier, ``{family: {label: controller name}}``: constant mixes
    (the loop's gain), constant gains and adaptive gains, the last two with the mix of the
    tuned baselines (C-JM without a tuning file)."""
    def mix_of(family):
        return tuning[f"best_{family}"]["name"].split("@")[0] if tuning is not None else "c-jm"

    return {
        "constant x": {f"x={x:g}": f"const:{x:g}" for x in MIX_GRID},
        f"constant gain ({mix_of('constant')})": {f"{g:g}": f"{mix_of('constant')}@{g:g}" for g in SWEEP_GAINS},
        f"adaptive gain ({mix_of('adaptive')})": {
            f"{a:g}/{b:g}/{c:g}": f"{mix_of('adaptive')}@adaptive:{a:g}:{b:g}:{c:g}" for a, b, c in SWEEP_ADAPTIVE},
    }


def paired_comparisons(results: Mapping, learned: Sequence[str], baselines: Sequence[str],
                       seed: int, reference: str | None = None, extra: Mapping | None = None) -> list[dict]:
    """The paired difference in cycles of each learned method against each baseline, and of
    every other of them (and ``extra`` records, e.g. the oracle's) against ``reference``."""
    from .metrics import convergence_cycles
    from .statistics import paired_difference

    records = {name: results[name].records for name in [*learned, *baselines]} | dict(extra or {})
    pairs = [(name, base) for name in learned for base in baselines]
    if reference is not None:
        pairs += [(name, reference) for name in records if name != reference and (name, reference) not in pairs]
    out = []
    for name, base in pairs:
        n = min(len(records[name]), len(records[base]))
        mine = [convergence_cycles(r) for r in records[name][:n]]
        theirs = [convergence_cycles(r) for r in records[base][:n]]
        out.append({"method": name, "baseline": base, **paired_difference(mine, theirs, seed=seed)})
    return out


def floor_summary(scenario: str, starts: np.ndarray, overrides: Mapping, seed: int) -> tuple[dict, list[int]]:
    """The floor's row (``summarise``'s keys; cycle statistics only) and its cycles per start."""
    from ..control.loop import make_loop
    from .floor import floor_cycles
    from .statistics import bootstrap_mean_ci, small_sample

    loop_options = {k: v for k, v in overrides.items() if k in ("dynamics", "max_steps")}
    loop = make_loop(scenario, "analytic", seed, **loop_options)
    cycles = floor_cycles(loop.sim, starts).astype(np.float64)
    mean, low, high = bootstrap_mean_ci(cycles, seed)
    nan = float("nan")
    row = {"method": "floor", "episodes": len(cycles), "successes": len(cycles), "success_rate": 1.0,
           "target_losses": 0, "cycles_mean": mean, "cycles_std": float(cycles.std(ddof=1)) if len(cycles) > 1 else nan,
           "cycles_median": float(np.median(cycles)), "cycles_ci_low": low, "cycles_ci_high": high,
           "ci_small_sample": small_sample(len(cycles)), "final_error_mean": nan, "fluctuation_mean": nan, "deviation_mean": nan, "path_ratio_mean": nan}
    return row, [int(c) for c in cycles]


def run_oracle(*, scenario: str, seed: int, episodes: int, oracle_episodes: int, beam: int,
               cache_dir: Path | None, starts: np.ndarray | None, overrides: Mapping,
               records: Mapping[str, list], specs: Mapping[str, object], learned: Sequence[str],
               analytic: bool, space: str = "mix", baseline: str = "A-JM",
               progress: Callable[[int], None] | None = None) -> tuple[dict, list]:
    """The oracle's search in ``space`` (``mix`` or ``mix_gain``) on the first ``oracle_episodes``
    episodes, its records, and each learned method's share of its gain over ``baseline`` (a
    method of ``specs``, or A-JM). The share compares like with like: analytic runs of the
    baseline and the learned policies on the oracle's episodes (``records`` reused when the
    evaluation itself was ``analytic``)."""
    from .oracle import baseline_laws, oracle_search
    from .oracle_replay import oracle_records, share_of_gain
    from .rollouts import evaluate

    count = min(int(oracle_episodes), int(episodes))
    gain_range = (float(overrides.get("gain_min", 0.05)), float(overrides.get("gain_max", 8.0)))
    loop_overrides = {k: v for k, v in overrides.items() if k not in ("gain_min", "gain_max")}
    # the bound then includes the baseline's law
    laws = baseline_laws(specs[baseline], space) if baseline in specs else []
    result = oracle_search(scenario=scenario, seed=seed, episodes=episodes, oracle_episodes=count,
                           starts=starts, overrides=loop_overrides, beam=beam, cache_dir=cache_dir,
                           space=space, gain_range=gain_range, laws=laws, progress=progress)
    bound = oracle_records(result, scenario=scenario, seed=seed, episodes=episodes, starts=starts,
                           method=BOUND, **loop_overrides)
    need = {baseline: specs.get(baseline, "a-jm"), **{n: specs[n] for n in learned}}
    runs = {n: records[n] for n in need if analytic and n in records}
    missing = {n: spec for n, spec in need.items() if n not in runs}
    if missing:
        runs.update(evaluate(missing, scenario=scenario, features="analytic", episodes=episodes,
                             seed=seed, starts=starts, **loop_overrides))
    shares = {n: share_of_gain(runs[n], runs[baseline], bound, seed=seed) for n in learned}
    gain = share_of_gain(runs[baseline], runs[baseline], bound, seed=seed)
    return {
        "episodes": count,
        "cached": result["cached"],
        "cache_path": result["cache_path"],
        "search": {"space": space, "beam": beam, "segment": result["segment"],
                   "segments": len(result["episodes"][0]["schedule"])},
        "per_episode": result["episodes"],
        "baseline": baseline,
        "gain_over_baseline": {k: gain[k] for k in gain if k not in ("learned_gain", "share", "learned_cycles")},
        "share_of_gain": shares,
    }, bound


def load_or_tune(path: str | Path, *, scenario: str, overrides: Mapping, episodes: int, seed: int,
                 log: Callable[[str], None] | None = None, retune: bool = False) -> dict:
    """The tuned baselines of ``path``, tuned on the training starts and written there first
    when the file does not exist (or, with ``retune``, in any case: the file is replaced
    whole). Raises ``ValueError`` for an unreadable file or one tuned for another scenario."""
    from .tuning import read_tuning, tune_baselines, write_tuning

    path = Path(path)
    if retune or not path.exists():
        if log is not None:
            log(f"tuning the baselines of {scenario} on {episodes} training starts -> {path}")
        tuned = tune_baselines(scenario=scenario, episodes=episodes, seed=seed,
                               overrides={k: v for k, v in overrides.items() if k != "gain"})
        write_tuning(tuned, path)
    tuning = read_tuning(path)
    if tuning["scenario"] != scenario:
        raise ValueError(f"{str(path)!r} holds baselines tuned for scenario {tuning['scenario']!r}, "
                         f"not {scenario!r}")
    return tuning


def env_overrides(checkpoints: Sequence, gain: float | None, dynamics: str) -> dict:
    """The env options of every method: ``dynamics``, and the gain (``gain``, else the first
    checkpoint's, a path or a ``VerifiedArchive``, else the loop's default)."""
    from ..control.law import check_gain
    from ..rl.checkpoint import read_checkpoint

    overrides = {"dynamics": dynamics}
    if checkpoints:
        overrides["gain"] = read_checkpoint(checkpoints[0])["env"]["make_env"]["gain"]
    if gain is not None:
        overrides["gain"] = float(check_gain(gain))
    return overrides


def evaluation_starts(path: str | None, scenario: str, seed: int) -> tuple[np.ndarray | None, list]:
    """The start poses of an evaluation and the start file's rows left out. With a start file,
    the poses of its rows that see the target (a ``ValueError`` when none does); without one,
    ``None`` (the scenario's own starts) once the first robot's start is checked, so that a
    scenario whose fixed start, or every draw, misses the target fails before any rollout
    (``StartNotVisibleError``, a ``ValueError``)."""
    if path is None:
        from ..sim.simulator import make_sim

        sim = make_sim(scenario, "analytic", seed=seed)
        try:
            sim.draw_start(0)
        finally:
            sim.close()
        return None, []
    from .starts import read_starts_csv, split_visible

    visible, skipped = split_visible(read_starts_csv(path), scenario)
    if not visible:
        raise ValueError(f"{path}: no start sees the target ({len(skipped)} row(s) not visible)")
    return np.stack([r.pose for r in visible]), skipped
