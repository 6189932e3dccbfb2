"""PNG plots of a study's rows (the figures of :mod:`isph.apps.figures.canvas`: no pyplot).

* :func:`plot_error_vs_time`: error against cost, one line per series, the
  Pareto front of each panel drawn over them;
* :func:`plot_convergence`: error against spacing (with an h^2 guide) and the
  observed order against n;
* :func:`plot_against_n`: a quantity (iterations, time) against n, one line
  per series, one panel per group.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..figures.canvas import save_png, subplots
from .records import group_by, pareto_front

__all__ = ["plot_against_n", "plot_convergence", "plot_error_vs_time", "save_plot", "style_cycle"]

MARKERS = "osD^vP*Xh<>"
COLOURS = [f"C{i}" for i in range(10)]
DPI = 100  # the README's figures stay under ~200 KB


def style_cycle(values: Sequence) -> dict:
    """value -> (colour, marker), in order of first appearance."""
    seen = list(dict.fromkeys(values))
    return {v: (COLOURS[i % 10], MARKERS[i % len(MARKERS)]) for i, v in enumerate(seen)}


def _finite(rows: Sequence[dict], *keys: str) -> list[dict]:
    def ok(v):
        return isinstance(v, int | float) and math.isfinite(v) and v > 0

    return [r for r in rows if all(ok(r.get(k)) for k in keys)]


def _panels(rows, panel_key):
    groups = group_by(rows, panel_key) if panel_key else {("",): list(rows)}
    return [(k[0], g) for k, g in groups.items()]


def save_plot(fig: Any, path: Path) -> Path:
    """Save a study plot: laid out tight, a PNG of at most 256 colours (line plots need
    no more: a third of the size)."""
    return save_png(fig, path, dpi=DPI, colours=256, tight=True)


def plot_error_vs_time(
    rows: Sequence[dict],
    path: Path,
    *,
    series: Callable[[dict], str],
    colour: Callable[[dict], str],
    marker: Callable[[dict], str],
    panel_key: str | None = None,
    panel_title: Callable[[object], str] = str,
    cost: str = "total_s",
    error: str = "error",
    order: str = "n",
    xlabel: str = "wall time [s]",
    ylabel: str = "relative L2 error",
    title: str = "",
    open_marker: Callable[[dict], bool] = lambda r: False,
    columns: int | None = None,
) -> Path:
    """Error against cost; one line per series (sorted by `order`), Pareto front in black
    (one panel per `panel_key` value, `columns` panels a row)."""
    rows = _finite(rows, cost, error)
    panels = _panels(rows, panel_key)
    ncol = min(columns or len(panels), len(panels))
    nrow = math.ceil(len(panels) / ncol)
    size = (6.5, 5.2) if nrow == 1 and ncol <= 2 else (3.9, 3.3)
    fig, axes = subplots(
        nrow, ncol, size=(size[0] * ncol, size[1] * nrow), squeeze=False, sharey="row"
    )
    colours = style_cycle([colour(r) for r in rows])
    markers = style_cycle([marker(r) for r in rows])
    for ax, (key, group) in zip(axes.flat, panels, strict=False):
        for _, members in group_by([{**r, "_s": series(r)} for r in group], "_s").items():
            members.sort(key=lambda r: r[order])
            r0 = members[0]
            c, m = colours[colour(r0)][0], markers[marker(r0)][1]
            face = "none" if open_marker(r0) else c
            ax.plot(
                [r[cost] for r in members],
                [r[error] for r in members],
                "-",
                color=c,
                marker=m,
                mfc=face,
                ms=5,
                lw=1.0,
                alpha=0.8,
            )
        front = pareto_front([r[cost] for r in group], [r[error] for r in group])
        if front.size:
            fx = [group[i][cost] for i in front]
            fy = [group[i][error] for i in front]
            ax.step(fx, fy, where="post", color="k", lw=2.2, alpha=0.55, zorder=0)
            ax.plot(fx, fy, "o", ms=11, mfc="none", mec="k", mew=1.3, label="Pareto front")
        ax.set(
            xscale="log",
            yscale="log",
            xlabel=xlabel,
            ylabel=ylabel,
            title=f"{title} {panel_title(key)}".strip(),
        )
        ax.grid(alpha=0.3, which="both")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    _legend(axes[0][0], colours, markers, front=True)
    return save_plot(fig, path)


def _legend(ax, colours: dict, markers: dict, front: bool = False, extra=()) -> None:
    """One legend for colours (lines) and markers (grey symbols)."""
    handles = [ax.plot([], [], "-", color=c)[0] for c, _ in colours.values()]
    handles += [ax.plot([], [], ls="", marker=m, color="0.3")[0] for _, m in markers.values()]
    labels = [str(k) for k in colours] + [str(k) for k in markers]
    if front:
        handles.append(ax.plot([], [], "o", ms=11, mfc="none", mec="k")[0])
        labels.append("Pareto front")
    for handle, label in extra:
        handles.append(handle)
        labels.append(label)
    ax.legend(handles, labels, fontsize=7.5, loc="best")


def plot_convergence(
    rows: Sequence[dict],
    path: Path,
    *,
    colour: Callable[[dict], str],
    marker: Callable[[dict], str],
    panel_key: str | None = None,
    panel_title: Callable[[object], str] = str,
    spacing: str = "dx",
    error: str = "error",
    observed: str = "observed_order",
    n: str = "n",
    slope: float = 2.0,
    xlabel: str = "particle spacing dx",
) -> Path:
    """Top: error against spacing with an h^slope guide; bottom: observed order against n.

    One line per (colour, marker) series.
    """
    rows = _finite(rows, spacing, error)
    panels = _panels(rows, panel_key)
    fig, axes = subplots(2, len(panels), size=(6.5 * len(panels), 8.5), squeeze=False)
    colours = style_cycle([colour(r) for r in rows])
    markers = style_cycle([marker(r) for r in rows])
    for col, (key, group) in enumerate(panels):
        top, bottom = axes[0][col], axes[1][col]
        tagged = [{**r, "_c": colour(r), "_m": marker(r)} for r in group]
        for (c_key, m_key), members in group_by(tagged, "_c", "_m").items():
            members.sort(key=lambda r: -r[spacing])
            style = dict(color=colours[c_key][0], marker=markers[m_key][1], ms=4, lw=1.0)
            top.plot([r[spacing] for r in members], [r[error] for r in members], "-", **style)
            orders = [(r[n], r.get(observed)) for r in members]
            orders = [(x, y) for x, y in orders if isinstance(y, float) and math.isfinite(y)]
            if orders:
                bottom.plot(*zip(*orders, strict=True), "-", **style)
        h = np.array(sorted({r[spacing] for r in group}))
        guide = []
        if h.size > 1:
            e_ref = min(r[error] for r in group if r[spacing] == h.max())
            guide = [(top.plot(h, e_ref * (h / h.max()) ** slope, "k--", lw=1)[0], f"h^{slope:g}")]
        top.set(xscale="log", yscale="log", xlabel=xlabel, ylabel="relative L2 error",
                title=panel_title(key))  # fmt: skip
        bottom.axhline(slope, color="k", ls="--", lw=1)
        bottom.axhline(0.0, color="0.5", lw=0.8)
        bottom.set(xscale="log", xlabel="n (particles)", ylabel="observed order", ylim=(-1.0, 4.0))
        for ax in (top, bottom):
            ax.grid(alpha=0.3, which="both")
        _legend(bottom, colours, markers, extra=guide)
    return save_plot(fig, path)


def plot_against_n(
    rows: Sequence[dict],
    path: Path,
    *,
    quantity: str,
    series: Callable[[dict], str],
    linestyle: Callable[[dict], str] = lambda r: "-",
    linestyle_label: Callable[[str], str] | None = None,
    panel: Callable[[dict], str] = lambda r: "",
    n: str = "n",
    ylabel: str | Callable[[str], str] = "",
    logy: bool = True,
    columns: int = 3,
) -> Path:
    """`quantity` against n, one line per series, one panel per `panel` value
    (`ylabel` may depend on the panel; `linestyle_label` names the line styles
    in the legend)."""
    rows = _finite(rows, n, quantity)
    groups = group_by([{**r, "_p": panel(r)} for r in rows], "_p")
    k = max(len(groups), 1)
    ncol = min(columns, k)
    nrow = math.ceil(k / ncol)
    fig, axes = subplots(nrow, ncol, size=(4.8 * ncol, 3.9 * nrow), squeeze=False)
    styles = style_cycle([series(r) for r in rows])
    for ax, (key, group) in zip(axes.flat, groups.items(), strict=False):
        lines = group_by([{**r, "_s": series(r), "_l": linestyle(r)} for r in group], "_s", "_l")
        labelled: set[str] = set()
        for (name, ls), members in lines.items():
            members.sort(key=lambda r: r[n])
            c, m = styles[name]
            label = None if name in labelled else name
            labelled.add(name)
            ax.plot([r[n] for r in members], [r[quantity] for r in members], ls, color=c,
                    marker=m, ms=4, label=label)  # fmt: skip
        if linestyle_label is not None:
            for ls in dict.fromkeys(linestyle(r) for r in group):
                ax.plot([], [], ls, color="0.3", label=linestyle_label(ls))
        ax.set(
            xscale="log",
            yscale="log" if logy else "linear",
            xlabel="n (particles)",
            ylabel=(ylabel(key[0]) if callable(ylabel) else ylabel) or quantity,
            title=key[0],
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(groups) :]:
        ax.set_visible(False)
    return save_plot(fig, path)
