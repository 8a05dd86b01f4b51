"""An evaluation as ``recipes/evaluate.py`` runs it: the methods by name, their paired
comparisons, and the oracle bound with the learned policies' share of its gain."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..options import MIX_GRID
from .report import BOUND

#: Method names of the paper's fixed Jacobians.
FIXED_NAMES = {"c-jm": "C-JM", "d-jm": "D-JM", "a-jm": "A-JM"}
#: The single learned method's name.
LEARNED_NAME = "VBC-DSPG"


def method_specs(checkpoints: Sequence[str], policy_names: Sequence[str], *, sweep: bool
                 ) -> tuple[dict[str, str], list[str], list[str], dict[float, str]]:
    """``(specs, learned, baselines, sweep)``: the policy spec string of every method by name
    (``rollouts.policy_from_spec``), the learned and the baseline methods, and the constant-x
    sweep's methods by ``x``. Raises ``ValueError`` on a bad name or checkpoint."""
    from .rollouts import CHECKPOINT_PREFIX, policy_from_spec

    specs, learned, baselines = {}, [], []
    for path in checkpoints:
        name = f"dspg:{path}" if len(checkpoints) > 1 else LEARNED_NAME
        spec = CHECKPOINT_PREFIX + str(path)
        policy_from_spec(spec)  # fails here, not in a worker
        specs[name] = spec
        learned.append(name)
    for name in policy_names:
        policy_from_spec(name)
        method = FIXED_NAMES.get(name, name)
        specs[method] = name
        baselines.append(method)
    grid = {}
    for x in MIX_GRID if sweep else ():
        grid[x] = f"const:{x:g}"
        specs.setdefault(grid[x], grid[x])
    return specs, learned, baselines, grid


def paired_comparisons(results: Mapping, learned: Sequence[str], baselines: Sequence[str],
                       seed: int) -> list[dict]:
    """Each learned method against each baseline: the paired difference in cycles."""
    from .metrics import convergence_cycles
    from .statistics import paired_difference

    out = []
    for name in learned:
        mine = [convergence_cycles(r) for r in results[name].records]
        for base in baselines:
            theirs = [convergence_cycles(r) for r in results[base].records]
            out.append({"method": name, "baseline": base, **paired_difference(mine, theirs, seed=seed)})
    return out


def run_oracle(*, scenario: str, seed: int, episodes: int, oracle_episodes: int, beam: int,
               cache_dir: Path | None, starts: np.ndarray | None, overrides: Mapping,
               records: Mapping[str, list], specs: Mapping[str, str], learned: Sequence[str],
               analytic: bool, progress: Callable[[int], None] | None = None) -> tuple[dict, list]:
    """The oracle's search on the first ``oracle_episodes`` episodes, its records, and each
    learned method's share of its gain over A-JM. The share compares like with like: analytic
    runs of A-JM and the learned policies on the oracle's episodes (``records`` reused when the
    evaluation itself was ``analytic``)."""
    from .oracle import oracle_records, oracle_search, share_of_gain
    from .rollouts import evaluate

    count = min(int(oracle_episodes), int(episodes))
    result = oracle_search(scenario=scenario, seed=seed, episodes=episodes, oracle_episodes=count,
                           starts=starts, overrides=overrides, beam=beam, cache_dir=cache_dir,
                           progress=progress)
    bound = oracle_records(result, scenario=scenario, seed=seed, episodes=episodes, starts=starts,
                           method=BOUND, **overrides)
    need = {"A-JM": "a-jm", **{n: specs[n] for n in learned}}
    runs = {n: records[n] for n in need if analytic and n in records}
    missing = {n: spec for n, spec in need.items() if n not in runs}
    if missing:
        runs.update(evaluate(missing, scenario=scenario, features="analytic", episodes=episodes,
                             seed=seed, starts=starts, **overrides))
    shares = {n: share_of_gain(runs[n], runs["A-JM"], bound, seed=seed) for n in learned}
    gain = share_of_gain(runs["A-JM"], runs["A-JM"], bound, seed=seed)
    return {
        "episodes": count,
        "cached": result["cached"],
        "cache_path": result["cache_path"],
        "search": {"beam": beam, "segment": result["segment"],
                   "segments": len(result["episodes"][0]["schedule"])},
        "per_episode": result["episodes"],
        "gain_over_a_jm": {k: gain[k] for k in gain if k not in ("learned_gain", "share", "learned_cycles")},
        "share_of_gain": shares,
    }, bound
