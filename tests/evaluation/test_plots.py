"""Every plot writes a valid PNG and SVG, atomically (no temporary left behind); the figures
draw what their records give, checked on the matplotlib objects against sums done here."""

from __future__ import annotations

import csv

import numpy as np
from factories import make_record
from matplotlib.container import ErrorbarContainer

from vbc_trl.evaluation.metrics import summarise
from vbc_trl.evaluation.plots import (
    SMOOTHING_EPOCHS,
    fig4_figure,
    learning_curve_figure,
    mix_figure,
    pareto_figure,
    plot_fig4,
    plot_learning_curve,
    plot_mix,
    plot_pareto,
    trailing_mean,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_png_and_svg(paths):
    assert sorted(p.suffix for p in paths) == [".png", ".svg"]
    for path in paths:
        data = path.read_bytes()
        if path.suffix == ".png":
            assert data.startswith(PNG_MAGIC)
        else:
            assert b"<svg" in data[:2000]
            assert data.rstrip().endswith(b"</svg>")


def assert_only_files(directory, paths):
    """Nothing but the final files is left, in particular no temporary."""
    assert sorted(p.name for p in directory.iterdir()) == sorted(p.name for p in paths)


def test_plot_fig4_one_row_per_method(tmp_path):
    found = np.ones((6, 2), dtype=bool)
    found[3:, 1] = False  # a lost marker is drawn as a broken line, not an error
    records = {"C-JM": [make_record(5, method="C-JM", found=found)], "VBC-DSPG": [make_record(4), make_record(0)]}
    paths = plot_fig4(records, tmp_path / "figs")
    assert {p.name for p in paths} == {"fig4.png", "fig4.svg"}
    assert_png_and_svg(paths)
    assert_only_files(tmp_path / "figs", paths)


def test_plot_mix(tmp_path):
    paths = plot_mix(make_record(6), tmp_path / "mix.png")
    assert {p.name for p in paths} == {"mix.png", "mix.svg"}
    assert_png_and_svg(paths)
    assert_only_files(tmp_path, paths)


def test_mix_figure_draws_the_records_mix_as_steps():
    mix = np.array([0.0, 0.9, 0.25, 1.0, 0.6, 0.1, 0.75])
    record = make_record(len(mix), method="VBC-DSPG", mix=mix)
    (ax,) = mix_figure(record).axes
    (line,) = ax.get_lines()
    np.testing.assert_array_equal(line.get_xdata(), np.arange(len(mix)))
    np.testing.assert_array_equal(line.get_ydata(), mix)
    assert line.get_drawstyle() == "steps-post"  # x(t) held over cycle t
    assert ax.get_title() == "VBC-DSPG: x(t)"
    assert ax.get_ylim() == (-0.02, 1.02)


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    """No date and no random SVG ids: regenerated results compare byte for byte."""
    first = plot_fig4({"C-JM": [make_record(5, method="C-JM")]}, tmp_path / "a" / "fig4")
    second = plot_fig4({"C-JM": [make_record(5, method="C-JM")]}, tmp_path / "b" / "fig4")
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


def _episodes(method, lengths, seed=0):
    """Episodes of ``lengths`` cycles with distinct, noisy features and twists."""
    rng = np.random.default_rng(seed)
    out = []
    for T in lengths:
        base = make_record(T, method=method)
        out.append(make_record(T, method=method, s=base.s + rng.normal(0, 1.5, base.s.shape),
                               twist=rng.normal(0.1, 0.05, (T, 3))))
    return out


def _line(ax, label):
    (line,) = [line for line in ax.get_lines() if line.get_label() == label]
    return line


def test_fig4_draws_the_mean_over_episodes_with_a_band_in_the_papers_order():
    records = {"VBC-DSPG": _episodes("VBC-DSPG", (4, 6, 5)), "D-JM": _episodes("D-JM", (7, 3), seed=1),
               "A-JM": _episodes("A-JM", (5,), seed=2), "C-JM": _episodes("C-JM", (6, 6), seed=3)}
    fig = fig4_figure(records)
    axes = np.array(fig.axes).reshape(-1, 3)
    assert [row[0].get_title().split(" (")[0] for row in axes] == ["A-JM", "C-JM", "D-JM", "VBC-DSPG"]
    assert "mean over the episodes, band ±1 sd" in fig.get_suptitle()
    # the mean computed by hand: an ended episode holds its last features and a zero twist
    eps = records["VBC-DSPG"]
    held = np.stack([np.concatenate([r.s, np.repeat(r.s[-1:], 6 - r.cycles, 0)]) for r in eps]) - eps[0].s_star
    twist = np.stack([np.concatenate([r.twist, np.zeros((6 - r.cycles, 3))]) for r in eps])
    error_ax, paths_ax, twist_ax = axes[3]
    np.testing.assert_allclose(_line(error_ax, "$e_{u,1}$").get_ydata(), held[:, :, 1, 0].mean(0))
    np.testing.assert_allclose(_line(error_ax, "$e_{v,0}$").get_ydata(), held[:, :, 0, 1].mean(0))
    np.testing.assert_allclose(_line(twist_ax, "$v_x$ (m/s)").get_ydata(), twist[:, :, 0].mean(0))
    vx, sd = twist[:, :, 0].mean(0), twist[:, :, 0].std(0)
    edges = twist_ax.collections[0].get_paths()[0].vertices[:, 1]  # the band of v_x: mean -+ 1 sd
    assert np.isclose(edges.max(), (vx + sd).max())
    assert np.isclose(edges.min(), (vx - sd).min())
    assert len(error_ax.collections) == 2 * 2  # a band per marker and axis
    assert {"start (mean)", "goal $s^*$"} <= {t.get_text() for t in paths_ax.get_legend().get_texts()}
    for column in range(3):  # every column shares its limits
        assert len({row[column].get_ylim() for row in axes}) == 1
        assert len({row[column].get_xlim() for row in axes}) == 1


def test_fig4_skips_markers_not_found():
    found = np.ones((6, 2), dtype=bool)
    found[3:, 1] = False
    records = [make_record(5, found=found), make_record(5)]
    fig = fig4_figure({"A": records})
    ydata = _line(fig.axes[0], "$e_{u,1}$").get_ydata()
    np.testing.assert_allclose(ydata[3:], (records[1].s - records[1].s_star)[3:, 1, 0])  # the other episode's


def test_pareto_has_error_bars_units_and_no_hidden_markers():
    def summary(cycles, **overrides):
        lengths = [cycles + k % 2 for k in range(4)]
        return summarise([make_record(T, twist=np.linspace([0.1, 0, 0], [0.2 + 0.1 * k, 0, 0], T), **overrides)
                          for k, T in enumerate(lengths)], seed=0)

    sweep = {"constant x": [(f"x={x:g}", summary(3 + k)) for k, x in enumerate((0.0, 0.5, 1.0))]}
    methods = {"VBC-DSPG": summary(4, method="VBC-DSPG"), "C-JM": summary(4, method="C-JM")}
    fig = pareto_figure(methods, sweep)
    (ax,) = fig.axes
    containers = {c.get_label(): c for c in ax.containers if isinstance(c, ErrorbarContainer)}
    assert {"VBC-DSPG", "C-JM"} <= set(containers)
    assert len(containers) == len(methods) + 3  # every family member has its bars too
    low, high = methods["C-JM"]["cycles_ci_low"], methods["C-JM"]["cycles_ci_high"]
    (xbars, _) = containers["C-JM"].lines[2]
    np.testing.assert_allclose(sorted(xbars.get_segments()[0][:, 0]), [low, high])
    learned, baseline = (containers[m].lines[0] for m in ("VBC-DSPG", "C-JM"))
    # the two sit on one spot: hollow markers of different sizes, so both stay visible
    assert learned.get_xydata().tolist() == baseline.get_xydata().tolist()
    assert learned.get_markerfacecolor() == baseline.get_markerfacecolor() == "none"
    assert learned.get_markersize() != baseline.get_markersize()
    assert "(control cycles" in ax.get_xlabel()
    assert "(m/s + rad/s" in ax.get_ylabel()


def test_learning_curve_is_smoothed_and_bands_several_runs():
    rng = np.random.default_rng(0)
    runs = {seed: [{"epoch": e, "return": -50.0 + e + rng.normal(0, 5), "success_rate": rng.uniform()}
                   for e in range(30 - 5 * seed)] for seed in range(3)}
    (ax_return, _) = learning_curve_figure({0: runs[0]}).axes
    raw = np.array([r["return"] for r in runs[0]])
    smooth = [raw[max(0, k - SMOOTHING_EPOCHS + 1): k + 1].mean() for k in range(len(raw))]
    np.testing.assert_allclose(_line(ax_return, f"trailing mean of {SMOOTHING_EPOCHS} epochs").get_ydata(), smooth)
    np.testing.assert_allclose(_line(ax_return, "per epoch").get_ydata(), raw)
    fig = learning_curve_figure(runs)
    _, ax_success = fig.axes
    curves = np.array([trailing_mean([r["success_rate"] for r in rows[:20]]) for rows in runs.values()])
    mean = _line(ax_success, f"mean of 3 runs, trailing mean of {SMOOTHING_EPOCHS} epochs")
    np.testing.assert_allclose(mean.get_xdata(), np.arange(20))  # the epochs every run reached
    np.testing.assert_allclose(mean.get_ydata(), curves.mean(0))
    (band,) = ax_success.collections
    edges = band.get_paths()[0].vertices[:, 1]
    assert np.isclose(edges.min(), curves.min())
    assert np.isclose(edges.max(), curves.max())
