"""The front of a preference-conditioned policy: one checkpoint trained with the fluctuation
weight drawn per episode and seen in its observation (``env.observation=preference``),
evaluated at several fixed weights on a ladder's held-out starts. Each weight gives a point
(mean cycles, mean fluctuation); their front's hypervolume is taken against the ladder's
reference point, so that it compares with the classical families' hypervolumes of that
ladder (``statistics.frontier``: constant x, constant gains, adaptive gains).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from .statistics import frontier

#: The family name of the policy's points in ``statistics.frontier``.
FAMILY = "preference"


def weight_label(weight: float) -> str:
    return f"w={weight:g}"


def preference_front(checkpoint, weights: Sequence[float], ladder: Mapping, progress=None) -> dict:
    """The checkpoint's summary at each weight on the starts of ``ladder`` (a ladder's
    ``results.json``: its scenario, features, dynamics, episodes and seed), its front and
    hypervolume against the ladder's reference (``statistics.frontier``: only weights at
    which every episode converged count), beside the ladder's families. ``checkpoint`` is a
    path or a ``VerifiedArchive``; it is read once, every weight evaluated from that read."""
    from ..rl.checkpoint import open_checkpoint
    from .metrics import summarise
    from .rollouts import evaluate

    archive = open_checkpoint(checkpoint)
    config = ladder["config"]
    summaries = {}
    for weight in weights:
        name = weight_label(weight)
        records = evaluate({name: archive}, scenario=config["scenario"],
                           features=config["features"], episodes=int(config["episodes"]), seed=int(config["seed"]),
                           dynamics=config["dynamics"], w_fluctuation=float(weight), on_cycles=progress)[name]
        summaries[name] = summarise(records, seed=int(config["seed"]))
    front = frontier(summaries, {FAMILY: {name: name for name in summaries}}, ladder["frontier"]["reference"])
    return {
        "checkpoint": str(archive.path), "scenario": config["scenario"], "episodes": int(config["episodes"]),
        "seed": int(config["seed"]), "weights": [float(w) for w in weights], "summaries": summaries,
        **front["families"][FAMILY], "reference": front["reference"],
        "families": {name: family["hypervolume"] for name, family in ladder["frontier"]["families"].items()},
    }


def write_front(result: Mapping, command: str, out: str | Path) -> list[Path]:
    """``results.json`` and ``results.md`` of ``result`` in the folder ``out``."""
    from ..store.files import write_texts

    return write_texts(out, {"results.json": json.dumps({"command": command, **result}, indent=2),
                             "results.md": markdown(result, command)})


def markdown(result: Mapping, command: str) -> str:
    """The front's table (one row per weight) and the hypervolumes beside the ladder's."""
    from .report import fmt

    lines = [f"# A preference-conditioned policy on `{result['scenario']}`", "", "Command:", "",
             f"    {command}", "",
             f"Checkpoint `{result['checkpoint']}`, on the ladder's held-out starts ({result['episodes']} episodes, "
             f"seed {result['seed']}).", "",
             "| weight | cycles | 95% CI | success | losses | fluctuation | on the front |",
             "|---|---:|---:|---:|---:|---:|---|"]
    for label, s in result["summaries"].items():
        lines.append(f"| {label} | {fmt(s['cycles_mean'])} | [{fmt(s['cycles_ci_low'])}, {fmt(s['cycles_ci_high'])}] "
                     f"| {fmt(s['success_rate'], '{:.2f}')} | {s['target_losses']} "
                     f"| {fmt(s['fluctuation_mean'], '{:.3f}')} | {'yes' if label in result['front'] else ''} |")
    reference = ", ".join(f"{x:.4g}" for x in result["reference"])
    lines += ["", f"Hypervolume against the ladder's reference ({reference}), larger is better:", "",
              "| front | hypervolume |", "|---|---:|",
              f"| this policy, every weight | {result['hypervolume']:.1f} |"]
    lines += [f"| {name} (ladder) | {value:.1f} |" for name, value in result["families"].items()]
    return "\n".join(lines) + "\n"
