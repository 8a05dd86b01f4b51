"""Figures of the evaluation: the paper's Fig. 4 over every method's episodes, the mix a
policy chose, the cycles-vs-fluctuation trade-off and the learning curves.

Figures are built on ``matplotlib.figure.Figure`` without pyplot, so no GUI backend is
selected, no global figure list grows and nothing needs closing; PNG renders with Agg. Fig. 4,
the mix, the trade-off and the learning curve are built by a ``*_figure`` function (what the
tests inspect). Every ``plot_*`` function writes its figure as PNG and SVG, each atomically
(``vbc_trl.store.files.atomic_output``) and without a date or random ids, so the same figure gives
the same bytes, and returns the paths written.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..control.record import EpisodeRecord
from ..store.files import atomic_output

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


#: The paper's order of the rows of Fig. 4; other methods follow in the order given.
PAPER_ORDER = ("A-JM", "C-JM", "D-JM")
_TWIST_LABELS = {3: ("$v_x$ (m/s)", "$v_y$ (m/s)", r"$\omega_z$ (rad/s)"),
                 6: ("$v_x$ (m/s)", "$v_y$ (m/s)", "$v_z$ (m/s)", r"$\omega_x$ (rad/s)",
                     r"$\omega_y$ (rad/s)", r"$\omega_z$ (rad/s)")}
FIG4_CAPTION = ("mean over the episodes, band ±1 sd; an episode that has ended holds its last "
                "features and a zero twist")


def paper_order(methods: Iterable[str]) -> list[str]:
    """``methods`` with those of ``PAPER_ORDER`` first, in that order, then the others."""
    methods = list(methods)
    return [m for m in PAPER_ORDER if m in methods] + [m for m in methods if m not in PAPER_ORDER]


def _held(values: np.ndarray, length: int, fill: float | None = None) -> np.ndarray:
    """``values`` (rows over cycles) continued to ``length`` rows with its last row, or with
    ``fill`` when given."""
    rest = np.repeat(values[-1:], length - len(values), axis=0)
    return np.concatenate([values, np.full_like(rest, fill) if fill is not None else rest])


def _mean_sd(stack: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation over the first axis, skipping NaNs (NaN where all are)."""
    finite = np.isfinite(stack)
    count = finite.sum(axis=0)
    values = np.where(finite, stack, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = values.sum(axis=0) / count
        sd = np.sqrt(np.where(finite, (values - mean) ** 2, 0.0).sum(axis=0) / count)
    return mean, sd


def episode_means(records: Sequence[EpisodeRecord]) -> dict[str, np.ndarray]:
    """What Fig. 4 draws of one method's episodes, over cycles ``0..max T``: the mean and the
    standard deviation of the feature error ``e = s - s*`` ``(T+1, N, 2)`` and of the twist
    ``(T, D)``, and the mean features ``(T+1, N, 2)``; an episode that has ended holds its last
    features and a zero twist, markers not found do not count."""
    length = max(r.cycles for r in records)
    features = np.stack([_held(r.visible_features(), length + 1) for r in records])
    twist = np.stack([_held(r.twist, length, 0.0) if r.cycles else np.zeros((length, r.twist.shape[1]))
                      for r in records])
    error_mean, error_sd = _mean_sd(features - records[0].s_star)
    twist_mean, twist_sd = _mean_sd(twist)
    return {"error_mean": error_mean, "error_sd": error_sd, "twist_mean": twist_mean,
            "twist_sd": twist_sd, "features_mean": _mean_sd(features)[0]}


def _band(ax, x, mean, sd, **style) -> None:
    ax.plot(x, mean, **style)
    ax.fill_between(x, mean - sd, mean + sd, color=style["color"], alpha=0.15, linewidth=0)


def _draw_feature_error(ax, means: Mapping[str, np.ndarray]) -> None:
    """Per-marker mean ``u`` (solid) and ``v`` (dashed) feature errors against cycles."""
    mean, sd = means["error_mean"], means["error_sd"]
    cycles = np.arange(len(mean))
    for i in range(mean.shape[1]):
        for k, (axis, ls) in enumerate((("u", "-"), ("v", "--"))):
            _band(ax, cycles, mean[:, i, k], sd[:, i, k], color=_marker_colour(i), ls=ls,
                  label=f"$e_{{{axis},{i}}}$")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set(xlabel="cycle", ylabel="feature error (px)")
    ax.legend(fontsize="x-small", ncol=2)


def _draw_feature_trajectories(ax, records: Sequence[EpisodeRecord], means: Mapping[str, np.ndarray]) -> None:
    """Mean feature paths in the image plane (each episode's path faint behind them), from the
    mean start (circle) to the goal ``s*`` (cross), inside the image."""
    width, height = records[0].image_size
    mean = means["features_mean"]
    # pixel centres are at integer coordinates, so the image spans -0.5 .. W - 0.5
    ax.add_patch(Rectangle((-0.5, -0.5), width, height, fill=False, color="k", lw=1))
    for i in range(mean.shape[1]):
        colour = _marker_colour(i)
        if len(records) > 1:
            for record in records:
                visible = record.visible_features()
                # rasterized: hundreds of faint paths would make the SVG megabytes of vertices
                ax.plot(visible[:, i, 0], visible[:, i, 1], color=colour, lw=0.4, alpha=0.25,
                        rasterized=True)
        ax.plot(mean[:, i, 0], mean[:, i, 1], color=colour, lw=1.5)
        ax.plot(*mean[0, i], "o", mfc="none", color=colour)
        ax.plot(*records[0].s_star[i], "x", color=colour, ms=8)
    ax.plot([], [], "o", mfc="none", color="k", label="start (mean)")
    ax.plot([], [], "x", color="k", ms=8, label="goal $s^*$")
    ax.legend(fontsize="x-small", loc="upper right")
    ax.set(xlabel="u (px)", ylabel="v (px)", xlim=(-0.5, width - 0.5), ylim=(height - 0.5, -0.5))
    ax.set_aspect("equal", adjustable="box")  # image rows grow downwards


def _draw_velocities(ax, means: Mapping[str, np.ndarray]) -> None:
    """The mean applied twist against cycles."""
    mean, sd = means["twist_mean"], means["twist_sd"]
    cycles = np.arange(len(mean))
    for k, label in enumerate(_TWIST_LABELS[mean.shape[1]]):
        _band(ax, cycles, mean[:, k], sd[:, k], color=f"C{k}", label=label)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set(xlabel="cycle", ylabel="velocity")
    ax.legend(fontsize="x-small")


def fig4_figure(records_by_method: Mapping[str, Sequence[EpisodeRecord]]) -> Figure:
    """The paper's Fig. 4 as one grid: a row per method in the paper's order
    (``paper_order``), its columns the feature error, the feature trajectories and the
    velocities, each the mean over that method's episodes with a ±1 sd band; every column
    shares its axes' limits, so the rows compare at a glance."""
    if not records_by_method or not all(records_by_method.values()):
        raise ValueError("fig4 needs at least one method, each with at least one episode")
    methods = paper_order(records_by_method)
    rows = len(methods)
    # Fixed margins: constrained layout would double the drawing time of this large grid.
    fig = Figure(figsize=(15, 4 * rows + 0.4))
    axes = fig.subplots(rows, 3, squeeze=False, sharex="col", sharey="col")
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.5 / (4 * rows), top=1 - 0.8 / (4 * rows),
                        wspace=0.25, hspace=0.35)
    fig.suptitle(f"Fig. 4: {FIG4_CAPTION}", fontsize="medium")
    for row, method in zip(axes, methods, strict=True):
        records = records_by_method[method]
        means = episode_means(records)
        _draw_feature_error(row[0], means)
        _draw_feature_trajectories(row[1], records, means)
        _draw_velocities(row[2], means)
        for ax, item in zip(row, ("Feature error", "Feature trajectories", "Velocities"), strict=True):
            ax.set_title(f"{method} ({len(records)} episodes): {item}")
    return fig


def plot_fig4(
    records_by_method: Mapping[str, Sequence[EpisodeRecord]], out_dir: str | os.PathLike
) -> list[Path]:
    """``fig4_figure`` of every method's episodes, written to ``out_dir/fig4.{png,svg}``."""
    return _save(fig4_figure(records_by_method), Path(out_dir) / "fig4")


def mix_figure(record: EpisodeRecord) -> Figure:
    """The Jacobian mix ``x(t)`` the controller used (1 = current, 0 = desired Jacobian), a
    step held over each cycle."""
    fig = Figure(figsize=(6, 3), layout="constrained")
    ax = fig.subplots()
    ax.step(np.arange(record.cycles), record.mix, where="post")
    ax.set(xlabel="cycle", ylabel="mix x", ylim=(-0.02, 1.02), title=f"{record.method}: x(t)")
    return fig


def plot_mix(record: EpisodeRecord, out_path: str | os.PathLike) -> list[Path]:
    """``mix_figure`` of ``record``, written to ``out_path`` (``.png`` and ``.svg``)."""
    return _save(mix_figure(record), out_path)


def _bars(point: Mapping[str, float]) -> tuple[list, list]:
    """Error bars of a summary: its cycles' and fluctuation's bootstrap intervals."""
    def bar(mean, low, high):
        return [[mean - low], [high - mean]] if np.isfinite(low) else [[0.0], [0.0]]

    return (bar(point["cycles_mean"], point["cycles_ci_low"], point["cycles_ci_high"]),
            bar(point["fluctuation_mean"], point.get("fluctuation_ci_low", np.nan),
                point.get("fluctuation_ci_high", np.nan)))


def pareto_figure(
    summary_points: Mapping[str, Mapping[str, float]], families: Mapping[str, list]
) -> Figure:
    """Mean convergence cycles against mean velocity fluctuation (the sum over an episode of
    ``||v_t - v_(t-1)||_1``, m/s and rad/s added), each with its 95 % bootstrap interval.

    ``summary_points`` maps a method name to a ``metrics.summarise`` dict, drawn as a hollow
    marker of its own shape, each a little larger than the one before and drawn above it, so
    that methods on one spot stay visible; ``families`` maps a family name (``constant x``,
    ``constant gain``, ...) to ``[(label, summary), ...]``, drawn as a line in the order
    given, each point labelled.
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
    ax.set(xlabel="mean convergence cycles (control cycles; 95 % interval; log scale)",
           ylabel="mean velocity fluctuation, sum of |dv| (m/s + rad/s; log scale)")
    ax.legend(fontsize="x-small")
    return fig


def plot_pareto(
    summary_points: Mapping[str, Mapping[str, float]],
    families: Mapping[str, list],
    out_path: str | os.PathLike,
) -> list[Path]:
    """``pareto_figure``, written to ``out_path`` (PNG and SVG)."""
    return _save(pareto_figure(summary_points, families), out_path)


#: Epochs of the trailing mean that smooths a learning curve.
SMOOTHING_EPOCHS = 10


def _read_rows(csv_path_or_rows: str | os.PathLike | Iterable[Mapping]) -> list[Mapping]:
    if isinstance(csv_path_or_rows, str | os.PathLike):
        with open(csv_path_or_rows, newline="") as f:
            return list(csv.DictReader(f))
    return list(csv_path_or_rows)


def trailing_mean(values: np.ndarray, window: int = SMOOTHING_EPOCHS) -> np.ndarray:
    """The mean of each value and the ``window - 1`` before it (fewer at the start)."""
    values = np.asarray(values, dtype=np.float64)
    sums = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def learning_curve_figure(runs: Mapping[str, str | os.PathLike | Iterable[Mapping]]) -> Figure:
    """Episode return and success rate against epoch, smoothed by a trailing mean over
    ``SMOOTHING_EPOCHS`` epochs. One run: its smoothed curve over its raw values (faint).
    Several runs (``runs`` maps a name, e.g. a seed, to a CSV file with the columns
    ``EPOCH``, ``RETURN`` and ``SUCCESS_RATE`` or to rows with those keys): the mean of their
    smoothed curves over the epochs all of them reached, with the band from the lowest to the
    highest."""
    tables = [_read_rows(run) for run in runs.values()]
    epochs = min((np.array([float(r[EPOCH]) for r in rows]) for rows in tables), key=len)
    fig = Figure(figsize=(6, 5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name, label in ((axes[0], RETURN, "return"), (axes[1], SUCCESS_RATE, "success rate")):
        raw = np.array([[float(r[name]) for r in rows[: len(epochs)]] for rows in tables])
        smooth = np.array([trailing_mean(values) for values in raw])
        if len(tables) == 1:
            ax.plot(epochs, raw[0], color="C0", alpha=0.3, lw=0.8, label="per epoch")
            ax.plot(epochs, smooth[0], color="C0", label=f"trailing mean of {SMOOTHING_EPOCHS} epochs")
        else:
            ax.plot(epochs, smooth.mean(axis=0), color="C0",
                    label=f"mean of {len(tables)} runs, trailing mean of {SMOOTHING_EPOCHS} epochs")
            ax.fill_between(epochs, smooth.min(axis=0), smooth.max(axis=0), color="C0", alpha=0.2,
                            linewidth=0, label="lowest to highest run")
        ax.set(ylabel=label)
    axes[1].set(xlabel="epoch", ylim=(-0.02, 1.02))
    axes[0].legend(fontsize="x-small")
    return fig


def plot_learning_curve(
    csv_path_or_rows: str | os.PathLike | Iterable[Mapping] | Mapping[str, str | os.PathLike | Iterable[Mapping]],
    out_path: str | os.PathLike,
) -> list[Path]:
    """``learning_curve_figure`` of one run (a CSV file or rows) or of several (a mapping of
    name to run), written to ``out_path`` (PNG and SVG)."""
    runs = csv_path_or_rows if isinstance(csv_path_or_rows, Mapping) else {"run": csv_path_or_rows}
    return _save(learning_curve_figure(runs), out_path)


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
