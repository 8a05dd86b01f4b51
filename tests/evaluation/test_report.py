"""The report: tables a reader can line up, and a result set whose files agree with each
other and with the records they came from."""

import csv
import json
import math
from types import SimpleNamespace

from factories import make_record

from vbc_trl.evaluation.metrics import summarise
from vbc_trl.evaluation.report import (
    SMALL_SAMPLE_MARK,
    SMALL_SAMPLE_NOTE,
    Report,
    fmt,
    format_table,
    markdown_table,
    slug,
    write_report,
)
from vbc_trl.evaluation.statistics import MIN_CI_SAMPLES, paired_difference


def _report():
    results = {name: SimpleNamespace(records=[make_record(c, method=name) for c in cycles], image_record=None)
               for name, cycles in (("L", (3, 4)), ("B", (4, 5)))}
    summaries = {name: summarise(r.records, seed=0) for name, r in results.items()}
    comparison = {"method": "L", "baseline": "B", "mean": -1.0, "ci_low": -1.0, "ci_high": -1.0,
                  "prob_improvement": 1.0, "pairs": 2, "ci_small_sample": True}
    config = {"scenario": "paper", "features": "analytic", "dynamics": "on", "episodes": 2,
              "seed": 0, "starts": None, "gain": None}
    return Report(command="python recipes/evaluate.py --x", config=config, results=results,
                  summaries=summaries, comparisons=[comparison], learned=["L"], main_methods=["L", "B"])


def test_tables_line_up_and_show_missing_values_as_a_dash():
    rows = [{"a": "x", "b": 1.0}, {"a": "longer", "b": math.nan}]
    columns = (("name", lambda r: r["a"]), ("value", lambda r: fmt(r["b"])))
    lines = format_table(rows, columns).splitlines()
    assert len({len(line) for line in lines}) == 1
    assert lines[3].endswith("-") and lines[2].endswith("1.0")
    assert markdown_table(rows, columns).splitlines()[1] == "|---|---:|"
    assert slug("dspg:runs/a b.ckpt") == "dspg-runs-a-b.ckpt"


def test_result_set_files_agree(tmp_path):
    report = _report()
    files = write_report(report, tmp_path)
    assert set(files) == {p.name for p in tmp_path.iterdir()}
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["command"] == report.command and [m["method"] for m in doc["methods"]] == ["L", "B"]
    assert doc["methods"][0]["cycles_mean"] == 3.5
    with open(tmp_path / "episodes.csv") as f:
        episodes = list(csv.DictReader(f))
    assert [(e["method"], e["episode"], e["cycles"]) for e in episodes] == [
        ("L", "0", "3"), ("L", "1", "4"), ("B", "0", "4"), ("B", "1", "5")]
    md = (tmp_path / "results.md").read_text()
    assert report.command in md and "| L | 2 | 3.5 |" in md and "- `fig4.png`" in md
    assert "Paired comparison" in md and "| L | B | 2 | -1.0 |" in md
    text = report.text()
    assert text.startswith("scenario=paper features=analytic dynamics=on episodes=2 seed=0")
    assert "P(improvement)" in text


def _report_of(episodes: dict[str, int]) -> Report:
    """A report of methods with the given numbers of converged episodes, each compared with
    the first on the common episodes."""
    results = {name: SimpleNamespace(records=[make_record(3 + k % 3, method=name) for k in range(n)],
                                     image_record=None) for name, n in episodes.items()}
    summaries = {name: summarise(r.records, seed=0) for name, r in results.items()}
    first, *others = episodes
    comparisons = []
    for name in others:
        n = min(episodes[name], episodes[first])
        cycles = [[float(r.cycles) for r in results[m].records[:n]] for m in (name, first)]
        comparisons.append({"method": name, "baseline": first, **paired_difference(*cycles, seed=0)})
    config = {"scenario": "paper", "features": "analytic", "dynamics": "on", "episodes": max(episodes.values()),
              "seed": 0, "starts": None, "gain": None}
    return Report(command="evaluate", config=config, results=results, summaries=summaries,
                  comparisons=comparisons, learned=[], main_methods=list(episodes))


def test_intervals_from_fewer_than_ten_episodes_are_flagged(tmp_path):
    few, enough = MIN_CI_SAMPLES - 1, MIN_CI_SAMPLES
    report = _report_of({"ENOUGH": enough, "FEW": few})
    write_report(report, tmp_path)
    doc = json.loads((tmp_path / "results.json").read_text())
    assert {m["method"]: m["ci_small_sample"] for m in doc["methods"]} == {"ENOUGH": False, "FEW": True}
    assert [(c["pairs"], c["ci_small_sample"]) for c in doc["comparisons"]] == [(few, True)]
    md = (tmp_path / "results.md").read_text()
    rows = {line.split(" | ")[0][2:]: line for line in md.splitlines() if line.startswith(("| ENOUGH", "| FEW"))}
    assert SMALL_SAMPLE_MARK not in rows["ENOUGH"] and f"]{SMALL_SAMPLE_MARK} |" in rows["FEW"]
    assert md.count(SMALL_SAMPLE_NOTE) == 2  # under the method table and under the paired table
    assert SMALL_SAMPLE_NOTE in report.text()


def test_no_flag_and_no_note_from_ten_episodes_on():
    report = _report_of({"A": MIN_CI_SAMPLES, "B": MIN_CI_SAMPLES + 2})
    assert [c["ci_small_sample"] for c in report.comparisons] == [False]
    for text in (report.markdown([]), report.text()):
        assert SMALL_SAMPLE_MARK not in text and SMALL_SAMPLE_NOTE not in text
