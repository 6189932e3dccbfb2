"""Line plots of a case against its reference data (centrelines, decays, profiles, fronts)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ...flow.energy import cumulative
from .canvas import new_figure, save_png

__all__ = [
    "Curve",
    "plot_comparison",
    "plot_energy",
    "plot_history",
    "plot_panels",
    "plot_profile",
]

#: a curve: (x, y)
Curve = tuple[Sequence[float], Sequence[float]]


def plot_comparison(
    path: str | os.PathLike[str],
    computed: Mapping[str, Curve],
    reference: Mapping[str, Curve] | None = None,
    *,
    size: tuple[float, float] = (6.0, 4.5),
    dpi: int = 100,
    **panel: Any,
) -> Any:
    """Lines of computed results against markers of reference data; writes a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        PNG file (written atomically).
    computed, reference : dict label -> (x, y)
        Curves drawn as lines, reference data as open markers (published
        points) or, with ``reference_lines=True``, dashed lines (analytic
        solutions).
    **panel
        ``xlabel``, ``ylabel``, ``title``, ``logx``, ``logy`` (energy decay:
        ``logy=True``), ``reference_lines``, ``computed_markers`` (dots for
        scattered particle values); see :func:`plot_panels`.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (its axes hold the plotted data).
    """
    return plot_panels(path, [{"computed": computed, "reference": reference, **panel}],
                       size=size, dpi=dpi)  # fmt: skip


def plot_panels(
    path: str | os.PathLike[str],
    panels: Sequence[Mapping[str, Any]],
    *,
    size: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Any:
    """Side-by-side comparison panels in one PNG (written atomically).

    Each panel is a dict: ``computed`` and optional ``reference`` (label ->
    (x, y)), ``xlabel``, ``ylabel``, ``title``, ``logx``, ``logy``,
    ``reference_lines`` (dashed black lines instead of open markers) and
    ``computed_markers`` (dots instead of lines).  `size` defaults to 5 x 4.5
    inches per panel.
    """
    fig = new_figure(size or (5.0 * len(panels), 4.5), dpi)
    for k, panel in enumerate(panels):
        _draw(fig.add_subplot(1, len(panels), k + 1), **panel)
    save_png(fig, path, tight=True)
    return fig


def _draw(
    ax: Any,
    computed: Mapping[str, Curve],
    reference: Mapping[str, Curve] | None = None,
    *,
    xlabel: str = "",
    ylabel: str = "",
    title: str | None = None,
    logx: bool = False,
    logy: bool = False,
    reference_lines: bool = False,
    computed_markers: bool = False,
) -> None:
    line = {"ls": "", "marker": ".", "ms": 3} if computed_markers else {"ls": "-"}
    for label, (x, y) in computed.items():
        ax.plot(np.asarray(x, float), np.asarray(y, float), label=label, **line)
    for label, (x, y) in (reference or {}).items():
        style = {"ls": "--", "color": "k"} if reference_lines else {"ls": "", "marker": "o"}
        ax.plot(np.asarray(x, float), np.asarray(y, float), mfc="none", label=label, **style)
    ax.set_xscale("log" if logx else "linear")
    ax.set_yscale("log" if logy else "linear")
    ax.set(xlabel=xlabel, ylabel=ylabel)
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()


def plot_profile(
    path: str | os.PathLike[str],
    coordinate: Sequence[float],
    value: Sequence[float],
    reference: Curve | None = None,
    *,
    labels: tuple[str, str] = ("isph", "reference"),
    axes: tuple[str, str] = ("y", "u"),
    vertical: bool = True,
    **options: Any,
) -> Any:
    """A profile value(coordinate) against reference (coordinate, value) points.

    `labels` name the curve and the reference, `axes` the coordinate and the
    value.  With `vertical` the coordinate runs up the plot (u(y) on a vertical
    centreline, a Poiseuille profile); otherwise along it (v(x) on a horizontal
    centreline).  Other keywords go to :func:`plot_comparison`.
    """

    def orient(c: Curve) -> Curve:
        return (c[1], c[0]) if vertical else c

    ref = {labels[1]: orient(reference)} if reference is not None else None
    xlabel, ylabel = axes[::-1] if vertical else axes
    return plot_comparison(
        path, {labels[0]: orient((coordinate, value))}, ref, xlabel=xlabel, ylabel=ylabel, **options
    )


def plot_history(
    path: str | os.PathLike[str],
    t: Sequence[float],
    value: Sequence[float],
    reference: Curve | None = None,
    *,
    labels: tuple[str, str] = ("isph", "reference"),
    ylabel: str = "",
    **options: Any,
) -> Any:
    """A time history (kinetic energy decay, front position) against a reference,
    drawn as a dashed line (an analytic decay) unless ``reference_lines=False``
    (measured points).  Other keywords (``logy``, ``title``) go to
    :func:`plot_comparison`."""
    ref = {labels[1]: reference} if reference is not None else None
    options.setdefault("reference_lines", True)
    return plot_comparison(path, {labels[0]: (t, value)}, ref, xlabel="t", ylabel=ylabel, **options)


def plot_energy(
    path: str | os.PathLike[str], records: Sequence[Any], *, scale: float = 1.0, **panel: Any
) -> Any:
    """A run's energy books (its step records' ``energy``; running sums by
    :func:`isph.flow.energy.cumulative`): each entry and the energy's change E - E0
    against t, divided by `scale` (e.g. E0 for relative values); other keywords go
    to :func:`plot_comparison`."""
    recs = [r for r in records if r.energy]
    t0 = recs[0].t - recs[0].dt if recs else 0.0
    t, sums = cumulative(t0, [r.t for r in recs], [r.energy for r in recs])
    curves = {k: (t, v / scale) for k, v in sums.items() if np.any(v)}
    panel.setdefault("ylabel", "cumulative energy" + (" / E0" if scale != 1.0 else ""))
    return plot_comparison(path, curves, xlabel="t", **panel)
