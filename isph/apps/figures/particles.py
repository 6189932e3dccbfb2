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
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ...errors import InputError
from ...flow.run_output import particle_fields
from ...particles import FLUID, ParticleSet
from .canvas import figure_image, new_figure, save_image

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

#: the colour of wall particles (fluid particles take the colour map)
WALL_COLOUR = "#b8b8b8"
#: margins of a panel figure in inches: left, bottom, top, gap between panels
_MARGINS = (0.6, 0.45, 0.4, 0.12)
#: the colour bar beside the panels, inches: gap, bar, its labels
_BAR = (0.15, 0.18, 0.85)


@dataclass(frozen=True)
class ParticleFrame:
    """The particles of one instant: positions (n, dim), their fields, the time if known."""

    points: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    time: float | None = None

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    @cached_property
    def fluid(self) -> np.ndarray:
        """Boolean mask of the fluid particles (every particle if the frame has no kind)."""
        kind = self.fields.get("kind")
        return np.ones(len(self.points), bool) if kind is None else np.asarray(kind) == FLUID

    def values(self, name: str) -> np.ndarray:
        """Field `name` per particle as floats; a vector field by its magnitude."""
        if name not in self.fields:
            raise InputError(
                f"field {name!r} is not in the frame; it has: {', '.join(self.fields)}"
            )
        a = np.asarray(self.fields[name], dtype=float)
        return np.linalg.norm(a, axis=1) if a.ndim == 2 else a

    @cached_property
    def spacing(self) -> float:
        """The particle spacing: the median of volume^(1/dim) over the fluid (every
        particle if there is none), or without a volume field the median distance to
        the nearest neighbour."""
        volume = self.fields.get("volume")
        if volume is not None:
            v = np.asarray(volume, float)
            v = v[self.fluid] if self.fluid.any() else v
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                return float(np.median(v) ** (1.0 / self.dim))
        return _nearest_spacing(self.points)

    def bounds(self, walls: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the box of the particle centres (the fluid's only, without `walls`),
        half a spacing wider each way."""
        pad = 0.5 * self.spacing
        x = self.points if walls or not self.fluid.any() else self.points[self.fluid]
        return x.min(axis=0) - pad, x.max(axis=0) + pad


def _nearest_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance (on a sample of at most 2000 points)."""
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 1.0
    sample = points[:: max(1, len(points) // 2000)]
    d, _ = cKDTree(points).query(sample, k=2)
    return float(np.median(d[:, 1])) or 1.0


def load_frame(source: Any, time: float | None = None) -> ParticleFrame:
    """A :class:`ParticleFrame` from a ``.vtu`` path, a ParticleSet, a Simulation, a
    (points, fields) pair or a ParticleFrame.

    A frame read from a file is 2D when every z is 0: its points and vector fields
    lose the padding column.  `time` overrides the source's (a Simulation's ``t``).
    """
    if isinstance(source, ParticleFrame):
        return source if time is None else ParticleFrame(source.points, source.fields, time)
    if isinstance(source, str | os.PathLike):
        from ...io import read_frame

        points, fields = read_frame(source)
        if np.all(points[:, 2] == 0):
            points = points[:, :2]
            fields = {k: a[:, :2] if a.ndim == 2 and a.shape[1] == 3 else a
                      for k, a in fields.items()}  # fmt: skip
        return ParticleFrame(np.ascontiguousarray(points), fields, time)
    ps = getattr(source, "particles", source)
    if isinstance(ps, ParticleSet):
        t = getattr(source, "t", None) if time is None else time
        return ParticleFrame(ps.x, particle_fields(ps), None if t is None else float(t))
    if isinstance(source, tuple) and len(source) == 2:
        return ParticleFrame(np.asarray(source[0], dtype=float), dict(source[1]), time)
    raise InputError(
        "source must be a .vtu path, a ParticleSet, a Simulation or (points, fields); "
        f"got {type(source).__name__}"
    )


def field_label(name: str, frame: ParticleFrame | None = None) -> str:
    """`name` with its unit (:data:`isph.flow.run_output.FRAME_FIELDS`); a vector as |name|."""
    from ...flow.run_output import FRAME_FIELDS

    vector = frame is not None and np.ndim(frame.fields.get(name)) == 2
    label = f"|{name}|" if vector else name
    unit = FRAME_FIELDS.get(name, ("", "-"))[1]
    return label if unit == "-" else f"{label} [{unit}]"


def value_range(
    frames: Sequence[ParticleFrame], name: str, *, walls: bool = False
) -> tuple[float, float]:
    """(min, max) of a field over the fluid particles of `frames` (with `walls`, over
    every particle); a flat field is widened by 0.5 each way."""
    lo, hi = np.inf, -np.inf
    for f in frames:
        v = f.values(name) if walls else f.values(name)[f.fluid]
        v = v[np.isfinite(v)]
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    if not np.isfinite(lo):
        return 0.0, 1.0
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        return lo - 0.5, hi + 0.5
    return lo, hi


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
        from .spheres import render_spheres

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
