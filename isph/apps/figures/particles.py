"""Particles as a picture: filled discs one particle spacing across, coloured by a field.

2D: matplotlib.  Each particle is a disc whose diameter is the particle
spacing dx *in data units* (an ``EllipseCollection`` with ``units="xy"``), so
the picture is right at any image size and any domain shape: neighbouring
discs touch as the particles do, a coarse run looks coarse, and no pixel size
has to be guessed from a camera.  The axes are the particles' bounding box
(half a spacing beyond the outermost centres) at equal aspect, and the figure
is sized to that box (:func:`panel_figure`), so the image is the domain, not
a domain floating in white.  Fluid discs take the colour map, wall discs are
plain grey (:data:`WALL_COLOUR`).  It renders with the Agg canvas
(:mod:`isph.apps.figures.canvas`): no display, no OpenGL, the same pixels on every
machine, and the same drawing serves a single render, a strip of snapshots
and the frames of an animation.

3D: spheres, with pyvista (:mod:`isph.apps.figures.spheres`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ...errors import InputError
from ...flow.run_output import particle_fields
from .canvas import figure_image, new_figure, save_image
from .frames import WALL_COLOUR, ParticleFrame, field_label, load_frame, value_range
from .spheres import render_spheres

__all__ = [
    "WALL_COLOUR",
    "ParticleFrame",
    "add_discs",
    "draw_particles",
    "field_label",
    "load_frame",
    "panel_figure",
    "particle_fields",
    "particle_figure",
    "render_field",
    "value_range",
]

#: margins of a panel figure in inches: left, bottom, top, gap between panels
_MARGINS = (0.6, 0.45, 0.4, 0.12)
#: the colour bar beside the panels, inches: gap, bar, its labels
_BAR = (0.15, 0.18, 0.85)


def add_discs(ax: Any, centres: np.ndarray, diameter: float, **style: Any) -> Any:
    """Filled discs of `diameter` (data units) at `centres` (m, 2) on `ax`, no edges.

    Returns
    -------
    matplotlib.collections.EllipseCollection
        The discs (`style` goes to it: ``facecolors``, ``cmap``, ...).
    """
    from matplotlib.collections import EllipseCollection

    n = len(centres)
    size = np.full(n, float(diameter))
    discs = EllipseCollection(
        size, size, np.zeros(n), units="xy", offsets=centres, offset_transform=ax.transData,
        edgecolors="none", **style,
    )  # fmt: skip
    ax.add_collection(discs)
    return discs


def draw_particles(
    ax: Any,
    frame: ParticleFrame,
    field: str = "speed",
    *,
    cmap: str = "viridis",
    clim: tuple[float, float] | None = None,
    walls: bool = True,
    bounds: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Any:
    """Draw a 2D frame's particles on `ax` as discs one spacing across.

    Fluid discs are coloured by `field` (a vector by its magnitude), wall discs
    grey (unless not `walls`).  The axes show `bounds` (default the frame's) at
    equal aspect.

    Returns
    -------
    matplotlib.collections.EllipseCollection
        The fluid discs (the mappable of a colour bar).
    """
    if frame.dim != 2:
        raise InputError(f"draw_particles draws 2D frames; this one is {frame.dim}D")
    d, fluid = frame.spacing, frame.fluid
    if walls and (~fluid).any():
        add_discs(ax, frame.points[~fluid], d, facecolors=WALL_COLOUR)
    coloured = add_discs(ax, frame.points[fluid], d, cmap=cmap)
    coloured.set_array(frame.values(field)[fluid])
    coloured.set_clim(*(clim or value_range([frame], field)))
    lo, hi = bounds if bounds is not None else frame.bounds()
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.tick_params(labelsize=8)
    return coloured


def panel_figure(
    panels: int,
    extent: tuple[float, float],
    *,
    size: tuple[float, float] | None = None,
    dpi: int = 100,
    panel_width: float | None = None,
) -> tuple[Any, list[Any], Any]:
    """A figure holding a row of `panels` equal-aspect axes of `extent` (width,
    height, data units) and a colour bar, with no blank beyond fixed margins.

    Without `size` (inches) the figure is sized to the panels: each `panel_width`
    inches wide (default 6 for one panel, 3.2 in a row; a tall domain gets that
    height instead).  With `size` the panels are as large as fit, centred.

    Returns
    -------
    (Figure, [Axes of the panels], Axes of the colour bar)
    """
    left, bottom, top, gap = _MARGINS
    bar = sum(_BAR)
    aspect = extent[1] / extent[0]
    fixed_w = left + (panels - 1) * gap + bar
    if size is None:
        width = panel_width or (6.0 if panels == 1 else 3.2)
        pw = width if aspect <= 1 else width / aspect
        size = (fixed_w + panels * pw, bottom + top + pw * aspect)
    else:
        pw = min((size[0] - fixed_w) / panels, (size[1] - bottom - top) / aspect)
        if pw <= 0:
            raise InputError(f"size {size} (inches) leaves no room for {panels} panel(s)")
    ph = pw * aspect
    x0 = left + 0.5 * (size[0] - fixed_w - panels * pw)
    y0 = bottom + 0.5 * (size[1] - bottom - top - ph)
    fig = new_figure(size, dpi)
    W, H = size

    def rect(x: float, w: float) -> list[float]:
        return [x / W, y0 / H, w / W, ph / H]

    axes = [fig.add_axes(rect(x0 + k * (pw + gap), pw)) for k in range(panels)]
    for ax in axes[1:]:
        ax.sharey(axes[0])
        ax.tick_params(labelleft=False)
    cax = fig.add_axes(rect(x0 + panels * pw + (panels - 1) * gap + _BAR[0], _BAR[1]))
    return fig, axes, cax


def particle_figure(
    frames: Sequence[ParticleFrame],
    field: str = "speed",
    *,
    titles: Sequence[str | None] | None = None,
    size: tuple[float, float] | None = None,
    dpi: int = 100,
    cmap: str = "viridis",
    clim: tuple[float, float] | None = None,
    walls: bool = True,
    bounds: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Any:
    """2D frames side by side, one colour scale, one colour bar (:func:`panel_figure`).

    `clim` defaults to the range of `field` over the fluid of every frame,
    `bounds` to the box around every frame's particles, `titles` to the times.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if not frames:
        raise InputError("particle_figure needs at least one frame")
    clim = clim or value_range(frames, field)
    if bounds is None:
        boxes = [f.bounds() for f in frames]
        bounds = (np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0))
    extent = (bounds[1][0] - bounds[0][0], bounds[1][1] - bounds[0][1])
    fig, axes, cax = panel_figure(len(frames), extent, size=size, dpi=dpi)
    titles = titles or [None if f.time is None else f"t = {f.time:.3g}" for f in frames]
    for ax, frame, title in zip(axes, frames, titles, strict=True):
        mappable = draw_particles(ax, frame, field, cmap=cmap, clim=clim, walls=walls,
                                  bounds=bounds)  # fmt: skip
        if title:
            ax.set_title(title, fontsize=10)
    fig.colorbar(mappable, cax=cax).set_label(field_label(field, frames[0]))
    return fig


def render_field(
    source: Any,
    field: str = "speed",
    path: str | os.PathLike[str] | None = None,
    *,
    window_size: tuple[int, int] | None = None,
    fluid_only: bool | None = None,
    cmap: str = "viridis",
    clim: tuple[float, float] | None = None,
    title: str | None = None,
    bounds: tuple[Sequence[float], Sequence[float]] | None = None,
    dpi: int = 100,
) -> np.ndarray:
    """Render particles coloured by `field`; write a PNG if `path` is given.

    Parameters
    ----------
    source : path of a .vtu frame, ParticleSet, Simulation, (points, fields) or ParticleFrame
    field : str
        A point-data name; a vector field is shown by its magnitude.  Fluid
        particles are coloured, wall particles drawn grey unless `fluid_only`
        (default: walls shown in 2D, hidden in 3D, where they would hide the fluid).
    path : str or os.PathLike, optional
        PNG file to write.
    window_size : (width, height), optional
        Image size in pixels (default: 2D sized to the domain, 3D 800 x 600).
    clim : (min, max), optional
        Colour range (default: the field's range over the fluid).
    title : str, optional
        Default: the field and the time, if known.
    bounds : (lo, hi), optional
        The region shown (default: the particles' box), e.g. fixed over the frames
        of an animation.
    dpi : int
        2D: pixels per inch of the figure (text and margins scale with it); a
        `window_size` under 4 x 3 inches at `dpi` lowers it.

    Returns
    -------
    ndarray (height, width, 3) of uint8
        The image.
    """
    frame = load_frame(source)
    frame.values(field)  # a missing field is an error before anything is drawn
    if title is None:
        title = field + ("" if frame.time is None else f", t = {frame.time:.3g}")
    walls = not (fluid_only if fluid_only is not None else frame.dim == 3)
    if frame.dim == 3:
        image = render_spheres(frame, field, window_size or (800, 600), walls=walls,
                               cmap=cmap, clim=clim, title=title, bounds=bounds)  # fmt: skip
    else:
        size = None
        if window_size is not None:  # a small image: fewer pixels per inch, not a tiny panel
            dpi = min(dpi, window_size[0] / 4.0, window_size[1] / 3.0)
            size = (window_size[0] / dpi, window_size[1] / dpi)
        fig = particle_figure([frame], field, titles=[title], size=size, dpi=dpi, cmap=cmap,
                              clim=clim, walls=walls, bounds=bounds)  # fmt: skip
        image = figure_image(fig)
    if path is not None:
        save_image(path, image)
    return image
