"""Every plot writes a valid PNG and SVG, atomically (no temporary left behind)."""

from __future__ import annotations

import csv

import numpy as np
from factories import make_record

from vbc_trl.evaluation.metrics import summarise
from vbc_trl.evaluation.plots import plot_fig4, plot_learning_curve, plot_mix, plot_pareto

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png_and_svg(paths):
    assert sorted(p.suffix for p in paths) == [".png", ".svg"]
    for path in paths:
        data = path.read_bytes()
        if path.suffix == ".png":
            assert data.startswith(PNG_MAGIC)
        else:
            assert b"<svg" in data[:2000] and data.rstrip().endswith(b"</svg>")


def assert_only_files(directory, paths):
    """Nothing but the final files is left, in particular no temporary."""
    assert sorted(p.name for p in directory.iterdir()) == sorted(p.name for p in paths)


def test_plot_fig4_one_row_per_method(tmp_path):
    found = np.ones((6, 2), dtype=bool)
    found[3:, 1] = False  # a lost marker is drawn as a broken line, not an error
    records = {"C-JM": make_record(5, method="C-JM", found=found), "VBC-DSPG": make_record(4)}
    paths = plot_fig4(records, tmp_path / "figs")
    assert {p.name for p in paths} == {"fig4.png", "fig4.svg"}
    assert_png_and_svg(paths)
    assert_only_files(tmp_path / "figs", paths)


def test_plot_mix(tmp_path):
    paths = plot_mix(make_record(6), tmp_path / "mix.png")
    assert {p.name for p in paths} == {"mix.png", "mix.svg"}
    assert_png_and_svg(paths)
    assert_only_files(tmp_path, paths)


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    """No date and no random SVG ids: regenerated results compare byte for byte."""
    first = plot_fig4({"C-JM": make_record(5, method="C-JM")}, tmp_path / "a" / "fig4")
    second = plot_fig4({"C-JM": make_record(5, method="C-JM")}, tmp_path / "b" / "fig4")
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert b"<dc:date>" not in first[1].read_bytes()


def test_plot_pareto(tmp_path):
    def summary(cycles, **overrides):
        return summarise([make_record(cycles, **overrides)], seed=0)

    sweep = {"constant x": [(f"x={x:g}", summary(3 + k, twist=np.full((3 + k, 3), x)))
                            for k, x in enumerate((0.0, 0.5, 1.0))]}
    methods = {"A-JM": summary(4), "VBC-DSPG": summary(3, method="VBC-DSPG")}
    paths = plot_pareto(methods, sweep, tmp_path / "pareto")
    assert_png_and_svg(paths)
    assert_only_files(tmp_path, paths)


def test_plot_learning_curve_from_csv_and_rows(tmp_path):
    rows = [{"epoch": e, "return": -50.0 + 4 * e, "success_rate": e / 10} for e in range(10)]
    csv_path = tmp_path / "log.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["epoch", "return", "success_rate"])
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "out"
    out.mkdir()
    from_csv = plot_learning_curve(csv_path, out / "curve_csv")
    from_rows = plot_learning_curve(rows, out / "curve_rows")
    assert_png_and_svg(from_csv)
    assert_png_and_svg(from_rows)
    assert_only_files(out, from_csv + from_rows)
