"""Figures of the evaluation: the paper's Fig. 4 per method, the mix a policy chose, the
cycles-vs-fluctuation trade-off and the learning curve.

Figures are built on ``matplotlib.figure.Figure`` without pyplot, so no GUI backend is
selected, no global figure list grows and nothing needs closing; PNG renders with Agg. Every
figure is written as PNG and SVG, each atomically (``vbc_trl.files.atomic_output``) and
without a date or random ids, so the same figure gives the same bytes; the functions return
the paths written.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..control.record import EpisodeRecord
from ..files import atomic_output

FORMATS = ("png", "svg")
#: Metadata left out, and the seed of the SVG element ids, so that files are reproducible.
_METADATA = {"png": None, "svg": {"Date": None}}
_SVG_HASH_SALT = "vbc-trl"
#: Columns ``plot_learning_curve`` reads from the training log.
EPOCH, RETURN, SUCCESS_RATE = "epoch", "return", "success_rate"
_MARKER_COLOURS = [f"C{i}" for i in range(10)]
_METHOD_MARKERS = "osD^v<>Pp*"


def _marker_colour(i: int) -> str:
    return _MARKER_COLOURS[i % len(_MARKER_COLOURS)]


def _save(fig: Figure, out_path: str | os.PathLike) -> list[Path]:
    """Write ``fig`` as ``<out_path>.png`` and ``.svg`` (a ``.png``/``.svg`` suffix on
    ``out_path`` is replaced, any other suffix kept)."""
    base = Path(out_path)
    if base.suffix.lower() in {f".{fmt}" for fmt in FORMATS}:
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in FORMATS:
        path = base.parent / f"{base.name}.{fmt}"
        with atomic_output(path) as tmp, matplotlib.rc_context({"svg.hashsalt": _SVG_HASH_SALT}):
            fig.savefig(tmp, format=fmt, dpi=120, metadata=_METADATA[fmt])
        paths.append(path)
    return paths


def _draw_feature_error(ax, record: EpisodeRecord) -> None:
    """Per-marker ``u`` (solid) and ``v`` (dashed) feature errors against cycles."""
    error = record.visible_features() - record.s_star
    cycles = np.arange(record.cycles + 1)
    for i in range(record.num_features):
        ax.plot(cycles, error[:, i, 0], color=_marker_colour(i), label=f"$e_{{u,{i}}}$")
        ax.plot(cycles, error[:, i, 1], color=_marker_colour(i), ls="--", label=f"$e_{{v,{i}}}$")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set(xlabel="cycle", ylabel="feature error (px)")
    ax.legend(fontsize="x-small", ncol=2)


def _draw_feature_trajectories(ax, record: EpisodeRecord) -> None:
    """Feature paths in the image plane, start (circle) to goal (cross), inside the image."""
    visible = record.visible_features()
    width, height = record.image_size
    # pixel centres are at integer coordinates, so the image spans -0.5 .. W - 0.5
    ax.add_patch(Rectangle((-0.5, -0.5), width, height, fill=False, color="k", lw=1))
    for i in range(record.num_features):
        colour = _marker_colour(i)
        ax.plot(visible[:, i, 0], visible[:, i, 1], color=colour, lw=1)
        ax.plot(*visible[0, i], "o", mfc="none", color=colour)
        ax.plot(*record.s_star[i], "x", color=colour, ms=8)
    ax.set(xlabel="u (px)", ylabel="v (px)")
    ax.set_aspect("equal")
    ax.margins(0.05)
    ax.invert_yaxis()  # image rows grow downwards


def _draw_velocities(ax, record: EpisodeRecord) -> None:
    """The applied body twist against cycles."""
    cycles = np.arange(record.cycles)
    for k, label in enumerate(("$v_x$ (m/s)", "$v_y$ (m/s)", r"$\omega_z$ (rad/s)")):
        ax.plot(cycles, record.twist[:, k], label=label)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set(xlabel="cycle", ylabel="velocity")
    ax.legend(fontsize="x-small")


def plot_fig4(
    records_by_method: Mapping[str, EpisodeRecord], out_dir: str | os.PathLike
) -> list[Path]:
    """The paper's Fig. 4 as one grid, a row per method: feature error, feature trajectories
    and velocities of that method's record. Written to ``out_dir/fig4.{png,svg}``."""
    if not records_by_method:
        raise ValueError("plot_fig4 needs at least one method")
    rows = len(records_by_method)
    # Fixed margins: constrained layout would double the drawing time of this large grid.
    fig = Figure(figsize=(15, 4 * rows))
    axes = fig.subplots(rows, 3, squeeze=False)
    fig.subplots_adjust(
        left=0.05,
        right=0.98,
        bottom=0.5 / (4 * rows),
        top=1 - 0.4 / (4 * rows),
        wspace=0.25,
        hspace=0.35,
    )
    for row, (method, record) in zip(axes, records_by_method.items(), strict=True):
        _draw_feature_error(row[0], record)
        _draw_feature_trajectories(row[1], record)
        _draw_velocities(row[2], record)
        for ax, item in zip(
            row, ("Feature error", "Feature trajectories", "Velocities"), strict=True
        ):
            ax.set_title(f"{method}: {item}")
    return _save(fig, Path(out_dir) / "fig4")


def plot_mix(record: EpisodeRecord, out_path: str | os.PathLike) -> list[Path]:
    """The Jacobian mix ``x(t)`` the controller used (1 = current, 0 = desired Jacobian)."""
    fig = Figure(figsize=(6, 3), layout="constrained")
    ax = fig.subplots()
    ax.step(np.arange(record.cycles), record.mix, where="post")
    ax.set(xlabel="cycle", ylabel="mix x", ylim=(-0.02, 1.02), title=f"{record.method}: x(t)")
    return _save(fig, out_path)


def _bars(point: Mapping[str, float]) -> tuple[list, list]:
    """Error bars of a summary: its cycles' and fluctuation's bootstrap intervals."""
    def bar(mean, low, high):
        return [[mean - low], [high - mean]] if np.isfinite(low) else [[0.0], [0.0]]

    return (bar(point["cycles_mean"], point["cycles_ci_low"], point["cycles_ci_high"]),
            bar(point["fluctuation_mean"], point.get("fluctuation_ci_low", np.nan),
                point.get("fluctuation_ci_high", np.nan)))


def plot_pareto(
    summary_points: Mapping[str, Mapping[str, float]],
    families: Mapping[str, list],
    out_path: str | os.PathLike,
) -> list[Path]:
    """Mean convergence cycles against mean velocity fluctuation (the sum over an episode of
    ``||v_t - v_(t-1)||_1``, m/s and rad/s added), each with its 95 % bootstrap interval.

    ``summary_points`` maps a method name to a ``metrics.summarise`` dict, drawn as a marker;
    ``families`` maps a family name (``constant x``, ``constant gain``, ...) to
    ``[(label, summary), ...]``, drawn as a line in the order given, each point labelled.
    """
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    for k, (family, points) in enumerate(families.items()):
        cycles = [p["cycles_mean"] for _, p in points]
        fluctuation = [p["fluctuation_mean"] for _, p in points]
        colour = _marker_colour(k + 5)
        ax.plot(cycles, fluctuation, "-", color=colour, alpha=0.6, lw=1)
        for label, point in points:
            xerr, yerr = _bars(point)
            ax.errorbar(point["cycles_mean"], point["fluctuation_mean"], xerr=xerr, yerr=yerr, fmt=".",
                        color=colour, ms=4, lw=0.6, capsize=1.5)
            ax.annotate(label, (point["cycles_mean"], point["fluctuation_mean"]), textcoords="offset points",
                        xytext=(3, 3), fontsize=6, color=colour)
        ax.plot([], [], "-", color=colour, marker=".", label=family)
    for k, (method, point) in enumerate(summary_points.items()):
        marker = _METHOD_MARKERS[k % len(_METHOD_MARKERS)]
        xerr, yerr = _bars(point)
        # open markers, drawn last and each a little larger: none hides another
        ax.errorbar(point["cycles_mean"], point["fluctuation_mean"], xerr=xerr, yerr=yerr, fmt=marker,
                    ms=7 + 1.5 * k, mfc="none", mew=1.5, color=_marker_colour(k), capsize=2, lw=0.8,
                    label=method, zorder=10 + k)
    ax.margins(0.1)
    ax.set_xscale("log")  # the families span decades: a gain too high oscillates for long
    ax.set_yscale("log")
    ax.set(xlabel="mean convergence cycles (95 % interval; log scale)",
           ylabel="mean velocity fluctuation, sum of |dv| (m/s + rad/s; log scale)")
    ax.legend(fontsize="x-small")
    return _save(fig, out_path)


def _read_rows(csv_path_or_rows: str | os.PathLike | Iterable[Mapping]) -> list[Mapping]:
    if isinstance(csv_path_or_rows, str | os.PathLike):
        with open(csv_path_or_rows, newline="") as f:
            return list(csv.DictReader(f))
    return list(csv_path_or_rows)


def plot_learning_curve(
    csv_path_or_rows: str | os.PathLike | Iterable[Mapping], out_path: str | os.PathLike
) -> list[Path]:
    """Episode return and success rate against epoch, from a CSV file with the columns
    ``EPOCH``, ``RETURN`` and ``SUCCESS_RATE`` or from rows (mappings) with those keys."""
    rows = _read_rows(csv_path_or_rows)

    def column(name: str) -> np.ndarray:
        return np.array([float(row[name]) for row in rows])

    epochs = column(EPOCH)
    fig = Figure(figsize=(6, 5), layout="constrained")
    ax_return, ax_success = fig.subplots(2, 1, sharex=True)
    ax_return.plot(epochs, column(RETURN))
    ax_return.set(ylabel="return")
    ax_success.plot(epochs, column(SUCCESS_RATE))
    ax_success.set(xlabel="epoch", ylabel="success rate", ylim=(-0.02, 1.02))
    return _save(fig, out_path)


def plot_learning_curves(curves: Mapping[str, Mapping], references: Mapping[str, float],
                         out_path: str | os.PathLike) -> list[Path]:
    """Cycles during training against frames and against wall time: per learner the mean over
    its seeds and the band from the best to the worst seed (``sweeps.learning_curves``),
    with ``references`` (name: cycles) as horizontal lines. The cycles axis is logarithmic, so
    that a learner that never converges does not flatten the others."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, axis, label in ((axes[0], "frames", "env steps (robot-steps)"), (axes[1], "seconds", "wall time (s)")):
        for i, (name, curve) in enumerate(curves.items()):
            if axis not in curve:
                continue
            c = curve[axis]
            ax.plot(c["x"], c["mean"], color=_marker_colour(i), label=f"{name} ({curve['seeds']} seeds)")
            ax.fill_between(c["x"], c["low"], c["high"], color=_marker_colour(i), alpha=0.2, linewidth=0)
        for j, (name, value) in enumerate(references.items()):
            ax.axhline(value, color="0.3", linestyle=("--", ":", "-.")[j % 3], linewidth=1, label=name)
        ax.set(xlabel=label, yscale="log")
    axes[0].set(ylabel="cycles (evaluation during training, log scale)")
    axes[0].legend(fontsize=8)
    return _save(fig, out_path)
