"""The report of an evaluation: text and Markdown tables, and the result set written to a
folder (``results.{json,csv,md}``, ``episodes.csv``, the figures and the MCAP rollouts).

Every file is written atomically (``vbc_trl.store.files.atomic_output``); the set as a whole is
made so by writing it into the fresh folder of ``vbc_trl.store.files.atomic_folder``, as
``recipes/evaluate.py --out`` does."""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..store.files import atomic_output
from .metrics import episode_metrics
from .statistics import MIN_CI_SAMPLES, frontier

BOUND = "oracle (bound)"
#: The version of the result schema (``docs/result_schema.md``): ``results.json`` of ``--out``
#: and the file of ``--json`` hold the same document, ``schema_version`` first.
SCHEMA_VERSION = 2
#: The mark of an interval over fewer than ``statistics.MIN_CI_SAMPLES`` values, and its note.
SMALL_SAMPLE_MARK = "†"
SMALL_SAMPLE_NOTE = (f"{SMALL_SAMPLE_MARK} an interval over fewer than {MIN_CI_SAMPLES} values (converged "
                     "episodes, pairs or seeds): too few for a bootstrap interval to be trusted.")


def fmt(value, spec="{:.1f}") -> str:
    """``value`` formatted, ``-`` for a missing or NaN value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return spec.format(value)


def interval(low: float, high: float, small_sample: bool, spec: str = "{:.1f}") -> str:
    """``[low, high]``, marked ``SMALL_SAMPLE_MARK`` when it comes from too few values; ``-``
    when there is none."""
    if low is None or math.isnan(low):
        return "-"
    return f"[{spec.format(low)}, {spec.format(high)}]" + (SMALL_SAMPLE_MARK if small_sample else "")


def small_sample_note(rows: Sequence[Mapping]) -> list[str]:
    """The lines to put under a table of ``rows``: a blank line and ``SMALL_SAMPLE_NOTE`` if
    one of their intervals is marked, else none."""
    return ["", SMALL_SAMPLE_NOTE] if any(r["ci_small_sample"] for r in rows) else []


def _ci(s) -> str:
    return interval(s["cycles_ci_low"], s["cycles_ci_high"], s["ci_small_sample"])


#: (title, cell) of the per-method table.
COLUMNS = (
    ("method", lambda s: s["method"]),
    ("episodes", lambda s: str(s["episodes"])),
    ("cycles", lambda s: fmt(s["cycles_mean"])),
    ("std", lambda s: fmt(s["cycles_std"])),
    ("median", lambda s: fmt(s["cycles_median"])),
    ("95% CI", _ci),
    ("success", lambda s: fmt(s["success_rate"], "{:.2f}")),
    ("losses", lambda s: str(s["target_losses"])),
    ("final err px", lambda s: fmt(s["final_error_mean"], "{:.2f}")),
    ("fluctuation", lambda s: fmt(s["fluctuation_mean"], "{:.3f}")),
    ("deviation px", lambda s: fmt(s["deviation_mean"], "{:.2f}")),
    ("path ratio", lambda s: fmt(s["path_ratio_mean"], "{:.3f}")),
    ("border px", lambda s: fmt(s.get("border_margin_min"), "{:.1f}")),
)
#: (title, cell) of the paired comparison table.
PAIRED_COLUMNS = (
    ("method", lambda c: c["method"]),
    ("baseline", lambda c: c["baseline"]),
    ("pairs", lambda c: str(c["pairs"])),
    ("diff cycles", lambda c: fmt(c["mean"], "{:+.1f}")),
    ("95% CI", lambda c: interval(c["ci_low"], c["ci_high"], c["ci_small_sample"], "{:+.1f}")),
    ("P(improvement)", lambda c: fmt(c["prob_improvement"], "{:.2f}")),
)


def format_table(rows: Sequence[Mapping], columns=COLUMNS) -> str:
    """A fixed-width text table."""
    cells = [[title for title, _ in columns]] + [[cell(r) for _, cell in columns] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def markdown_table(rows: Sequence[Mapping], columns=COLUMNS) -> str:
    head = "| " + " | ".join(title for title, _ in columns) + " |"
    rule = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(columns))) + "|"
    body = ["| " + " | ".join(cell(r) for _, cell in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "method"


def _start_columns(pose) -> dict:
    """A start pose as named columns: planar ``(x, y, yaw)``, or a free camera's ``wMc``."""
    if len(pose) == 3:
        return {"start_x_m": pose[0], "start_y_m": pose[1], "start_yaw_deg": math.degrees(pose[2])}
    names = ("start_tx_m", "start_ty_m", "start_tz_m", "start_tux_deg", "start_tuy_deg", "start_tuz_deg")
    return {n: (v if i < 3 else math.degrees(v)) for i, (n, v) in enumerate(zip(names, pose, strict=True))}


@dataclass
class Report:
    """Everything an evaluation leaves: its command and settings, the results of every method
    (``MethodResult`` by name), their summaries, the paired comparisons, the oracle part and
    the skipped start rows."""

    command: str
    config: dict
    results: Mapping
    summaries: Mapping[str, dict]
    comparisons: list[dict]
    learned: list[str]
    main_methods: list[str]
    sweep: Mapping[str, Mapping[str, str]] = field(default_factory=dict)  # {family: {label: method}}
    skipped: list = field(default_factory=list)
    oracle: dict | None = None
    bound_summary: dict | None = None
    floor_summary: dict | None = None
    floor: list[int] | None = None  # the floor of each episode
    tuning: dict | None = None  # the tuned baselines file's content

    @property
    def rows(self) -> list[dict]:
        rows = [dict(s, kind="method") for s in self.summaries.values()]
        if self.bound_summary is not None:
            rows.append(dict(self.bound_summary, kind="bound"))
        if self.floor_summary is not None:
            rows.append(dict(self.floor_summary, kind="floor"))
        return rows

    def episode_rows(self) -> list[dict]:
        rows = []
        for name, result in self.results.items():
            for i, record in enumerate(result.records):
                rows.append({"episode": i, **_start_columns(record.start_pose), **episode_metrics(record),
                             "method": name})
        return rows

    def text(self) -> str:
        """The tables and the oracle's lines, as the CLI prints them."""
        c = self.config
        lines = [f"scenario={c['scenario']} features={c['features']} dynamics={c['dynamics']} "
                 f"episodes={c['episodes']} seed={c['seed']}", format_table(self.rows)]
        if self.comparisons:
            lines += ["", format_table(self.comparisons, PAIRED_COLUMNS)]
        lines += small_sample_note([*self.rows, *self.comparisons])
        if self.oracle is not None:
            g, base = self.oracle["gain_over_baseline"], self.oracle["baseline"]
            lines.append(f"\n{BOUND}: analytic, first {self.oracle['episodes']} episodes"
                         f"{' (cached)' if self.oracle['cached'] else ''}; gain over {base} "
                         f"{fmt(g['bound_gain'])} cycles")
            for name, share in self.oracle["share_of_gain"].items():
                lines.append(f"  {name}: gain over {base} {fmt(share['learned_gain'])} cycles, share "
                             f"of the bound's gain {fmt(share['share'], '{:.0%}')}")
        if self.skipped:
            lines.append(f"\nskipped (not visible): {', '.join(f'line {r.line}' for r in self.skipped)}")
        return "\n".join(lines)

    def document(self) -> dict:
        """``results.json``, and the file of ``--json``: one schema (``SCHEMA_VERSION``), whose
        ``methods`` are every method's row, the oracle's bound (``kind`` ``bound``) and the
        floor (``kind`` ``floor``) included."""
        document = {"schema_version": SCHEMA_VERSION, "command": self.command, "config": self.config,
                    "methods": self.rows,
                    "comparisons": self.comparisons,
                    "skipped_starts": [dict(r.as_dict(), reason="not visible") for r in self.skipped],
                    "oracle": self.oracle, "episodes": self.episode_rows()}
        if self.floor is not None:
            document["floor"] = self.floor
        if self.tuning is not None:
            document["tuning"] = self.tuning
        if self.sweep:
            document["frontier"] = self.frontier()
        return document

    def frontier(self) -> dict:
        return frontier(self.summaries, self.sweep)

    def markdown(self, files: Sequence[str]) -> str:
        """``results.md``, listing ``files`` beside itself."""
        c = self.config
        md = [f"# Evaluation: scenario `{c['scenario']}`", "", "Produced by:", "", "```",
              self.command, "```", "",
              f"features={c['features']}, dynamics={c['dynamics']}, episodes={c['episodes']}, "
              f"seed={c['seed']}; every method ran the same starts with the same noise (paired). "
              "Cycle statistics are over the converged episodes.", "", markdown_table(self.rows),
              *small_sample_note(self.rows), ""]
        if self.tuning is not None:
            t = self.tuning
            md += ["## Tuned baselines", "",
                   f"Tuned on {t['episodes']} training starts (robot seeds from {t['train_seed']}, none of "
                   f"the evaluation's): the best constant gain `{t['best_constant']['name']}` and the best "
                   f"adaptive gain `{t['best_adaptive']['name']}`, "
                   + ("each with its mix searched in [0, 1]" if t.get("version", 1) >= 2 else "over C-JM, D-JM and A-JM")
                   + " (`vbc_trl.evaluation.tuning`).", ""]
        if self.floor_summary is not None:
            md += ["`floor` is not a method: the fewest cycles any controller could need from each start "
                   "under the speed and acceleration limits (`vbc_trl.evaluation.floor`).", ""]
        if self.comparisons:
            md += ["## Paired comparison (cycles, method minus baseline; negative: the method is faster)", "",
                   markdown_table(self.comparisons, PAIRED_COLUMNS),
                   *small_sample_note(self.comparisons), ""]
        if self.oracle is not None:
            md += self._oracle_markdown()
        if self.sweep:
            f = self.frontier()
            md += ["## Frontier (mean cycles against mean fluctuation)", "",
                   f"Hypervolume of each family's front, up to the reference point (cycles, fluctuation) "
                   f"= ({f['reference'][0]:.1f}, {f['reference'][1]:.3f}); larger is better:", "",
                   "| family | hypervolume | front |", "|---|---:|---|"]
            md += [f"| {name} | {fam['hypervolume']:.2f} | {', '.join(fam['front'])} |"
                   for name, fam in f["families"].items()]
            excluded = {name: fam["excluded"] for name, fam in f["families"].items() if fam["excluded"]}
            md += ["", "Members that lost the target in some episode are left out of the fronts: "
                   + "; ".join(f"{name}: {', '.join(e)}" for name, e in excluded.items()) + "." if excluded else "", ""]
        if self.skipped:
            md += ["## Skipped starts", "", "| line | x_m | y_m | yaw_deg | status |",
                   "|---:|---:|---:|---:|---|"]
            md += [f"| {r.line} | {r.x_m:g} | {r.y_m:g} | {r.yaw_deg:g} | not visible |" for r in self.skipped]
            md.append("")
        md += ["## Files", "", *[f"- `{f}`" for f in [*files, "results.md"]], ""]
        return "\n".join(md)

    def _oracle_markdown(self) -> list[str]:
        o = self.oracle
        g, base = o["gain_over_baseline"], o["baseline"]
        searched = ("x in 0, 0.1, ..., 1" if o["search"].get("space", "mix") == "mix"
                    else "x in 0, 0.5, 1 and the gain on a log grid")
        md = ["## Oracle bound", "",
              f"`{BOUND}` is not a method: a clairvoyant piecewise-constant schedule per start "
              f"({o['search']['segments']} segments of {o['search']['segment']} cycles, "
              f"beam search over {searched}), analytic features, the evaluation's noise, "
              f"on the first {o['episodes']} episodes.", "",
              f"Bound's gain over {base} (analytic): {fmt(g['bound_gain'])} cycles over {g['pairs']} "
              f"episodes ({base} {fmt(g.get('baseline_cycles'))}, bound {fmt(g.get('bound_cycles'))}).", ""]
        for name, share in o["share_of_gain"].items():
            md.append(f"- {name}: gain over {base} {fmt(share['learned_gain'])} cycles = "
                      f"{fmt(share['share'], '{:.0%}') if math.isfinite(share['share']) else '-'} "
                      "of the bound's gain (analytic, same episodes)")
        return [*md, ""]


def report_json(report: Report) -> str:
    """``report.document()`` as the text of ``results.json`` and of ``--json``."""
    return json.dumps(report.document(), indent=2, default=float)


def write_report(report: Report, out: Path) -> list[str]:
    """Write the result set of ``report`` into the folder ``out``: the tables, the figures and
    an MCAP file for each method with an image rollout; returns the file names. Files of
    ``out`` it does not write are left as they are: give it a fresh folder (``atomic_folder``)
    for a set that holds nothing else."""
    from .mcap import export_rollout
    from .plots import plot_fig4, plot_mix, plot_pareto

    out.mkdir(parents=True, exist_ok=True)
    with atomic_output(out / "results.json") as tmp:
        tmp.write_text(report_json(report))
    rows, episodes = report.rows, report.episode_rows()
    keys = ["kind", *report.summaries[next(iter(report.summaries))].keys()]
    for path, fields, data in ((out / "results.csv", keys, rows),
                               (out / "episodes.csv", list(episodes[0].keys()), episodes)):
        with atomic_output(path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(data)
    files = ["results.json", "results.csv", "episodes.csv"]
    results = report.results
    files += [p.name for p in plot_fig4({n: results[n].records for n in report.main_methods}, out)]
    for name in report.learned:
        base = "mix" if len(report.learned) == 1 else f"mix_{slug(name)}"
        files += [p.name for p in plot_mix(results[name].records[0], out / base)]
    if report.sweep:
        main = {n: report.summaries[n] for n in report.main_methods}
        families = {family: [(label, report.summaries[m]) for label, m in members.items()]
                    for family, members in report.sweep.items()}
        files += [p.name for p in plot_pareto(main, families, out / "pareto")]
    for name in report.main_methods:
        record = results[name].image_record
        if record is not None:
            mcap = export_rollout(record, out / f"rollout_{slug(name)}.mcap", scenario=report.config["scenario"])
            files.append(mcap.name)
    with atomic_output(out / "results.md") as tmp:
        tmp.write_text(report.markdown(files))
    return [*files, "results.md"]


#: One figure of a set, PNG and SVG (fig4 of a two-episode set: 375 kB).
FIGURE_BYTES = 500_000
#: One episode of one method, in ``results.json`` and ``episodes.csv`` (about 600 bytes).
EPISODE_ROW_BYTES = 1_000
#: What an MCAP frame holds beside its JPEG: annotations, poses, the scene's updates.
FRAME_OTHER_BYTES = 1_000


def estimated_set_bytes(*, methods: int, episodes: int, rollouts: int, figures: int, max_steps: int,
                        image_size: tuple[int, int]) -> int:
    """About how many bytes ``write_report`` writes, from what the set will hold, before any
    of it is made, erring high. The MCAP rollouts dominate: each at most ``max_steps + 1``
    frames, each a JPEG of ``width * height / 16`` bytes (the rendered scene, a plain ceiling
    and four discs, compresses to about 3.6 kB at 320x240: a 111-frame rollout takes 399 kB)
    and ``FRAME_OTHER_BYTES``; then ``FIGURE_BYTES`` per figure and ``EPISODE_ROW_BYTES`` per
    episode of each method."""
    width, height = image_size
    frame = width * height // 16 + FRAME_OTHER_BYTES
    return rollouts * (max_steps + 1) * frame + figures * FIGURE_BYTES + methods * episodes * EPISODE_ROW_BYTES
