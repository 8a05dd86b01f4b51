"""The report of a comparison of learners (``vbc_trl.evaluation.sweeps.compare_learners``):
Markdown tables, and the result set written to a folder (``results.json``, ``results.md``,
``curves.png``/``.svg``), every file atomically."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from ..store.files import write_texts
from .report import SCHEMA_VERSION, fmt, interval, small_sample_note
from .statistics import small_sample


def _over_seeds(entry: Mapping, seeds: int, spec: str = "{:.1f}") -> str:
    return f"{fmt(entry['iqm'], spec)} {interval(entry['ci_low'], entry['ci_high'], small_sample(seeds), spec)}"


def _difference(d: Mapping) -> str:
    return f"{fmt(d['mean'], '{:+.1f}')} {interval(d['ci_low'], d['ci_high'], d['ci_small_sample'], '{:+.1f}')}"


def markdown(result: Mapping, command: str) -> str:
    """The comparison's tables: the learners over seeds, the baselines, the oracle and the
    floor, and every run."""
    ref = result["reference"]
    lines = [
        f"# Learners on `{result['scenario']}`", "",
        "Command:", "", f"    {command}", "",
        f"Held-out: {result['episodes']} starts (robot seeds {result['seed']}..{result['seed'] + result['episodes'] - 1}),"
        f" analytic features; training score on the training starts (seeds from {result['train_seed']:,}).", "",
        "## Learners over seeds (IQM and 95% bootstrap interval over seeds)", "",
        "| learner | seeds | frames per run | cycles | success | losses | fluctuation | best seed "
        f"| its cycles | vs {ref} | vs oracle |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, entry in result["learners"].items():
        agg, seeds = entry["aggregate"], len(entry["seeds"])
        frames = sum(entry["frames"]) / len(entry["frames"])
        lines.append(
            f"| {name} | {seeds} | {frames:,.0f} | {_over_seeds(agg['cycles_mean'], seeds)} "
            f"| {_over_seeds(agg['success_rate'], seeds, '{:.2f}')} "
            f"| {_over_seeds(agg['target_losses'], seeds, '{:.0f}')} "
            f"| {_over_seeds(agg['fluctuation_mean'], seeds, '{:.3f}')} | {entry['best_seed']} "
            f"| {fmt(entry['best_summary']['cycles_mean'])} | {_difference(entry['vs_tuned_adaptive'])} "
            f"| {_difference(entry['vs_oracle'])} |")
    flagged = [{"ci_small_sample": small_sample(len(e["seeds"]))} for e in result["learners"].values()]
    flagged += [e[k] for e in result["learners"].values() for k in ("vs_tuned_adaptive", "vs_oracle")]
    oracle = result["oracle"]
    lines += [
        *small_sample_note(flagged), "", "\"vs\" columns: the best seed by training score, paired, in cycles (negative: the learner is "
        f"faster); against the oracle on its first {oracle['episodes']} episodes.", "",
        "## Baselines, oracle and floor (held-out starts)", "",
        "| method | episodes | cycles | 95% CI | success | losses | fluctuation |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    rows = [*result["baselines"].values(), {**oracle["summary"], "method": f"{oracle['method']}: first "
                                             f"{oracle['episodes']} episodes"}, result["floor"]]
    for s in rows:
        lines.append(f"| {s['method']} | {s['episodes']} | {fmt(s['cycles_mean'])} "
                     f"| {interval(s['cycles_ci_low'], s['cycles_ci_high'], s['ci_small_sample'])} "
                     f"| {fmt(s['success_rate'], '{:.2f}')} | {s['target_losses']} "
                     f"| {fmt(s.get('fluctuation_mean'), '{:.3f}')} |")
    lines += [*small_sample_note(rows), "", f"{ref} against the oracle on its episodes: {_difference(oracle['reference_vs_oracle'])} cycles.",
              "", "## Every run", "",
              "| run | frames | training score | training success | held-out cycles | success | losses "
              "| fluctuation | checkpoint |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for run in result["runs"]:
        s = run["summary"]
        lines.append(f"| {run['name']} | {run['frames']:,} | {fmt(run['training_score'])} "
                     f"| {fmt(run['training_success_rate'], '{:.2f}')} | {fmt(s['cycles_mean'])} "
                     f"| {fmt(s['success_rate'], '{:.2f}')} | {s['target_losses']} "
                     f"| {fmt(s['fluctuation_mean'], '{:.3f}')} | `{run['checkpoint']}` |")
    return "\n".join(lines) + "\n"


def write_comparison(result: Mapping, command: str, out: Path) -> list[Path]:
    """``results.json`` (``schema_version`` first, ``report.SCHEMA_VERSION``), ``results.md``
    and the learning curves in the folder ``out``."""
    from .plots import plot_learning_curves

    document = {"schema_version": SCHEMA_VERSION, "command": command, **result}
    written = write_texts(out, {"results.json": json.dumps(document, indent=2, default=float),
                                "results.md": markdown(result, command)})
    references = {result["reference"]: result["baselines"][result["reference"]]["cycles_mean"],
                  "oracle (first episodes)": result["oracle"]["summary"]["cycles_mean"]}
    return written + plot_learning_curves(result["curves"], references, Path(out) / "curves")
