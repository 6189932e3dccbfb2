"""The flow as a field: the particle velocity on a regular grid, drawn with streamlines.

The particle velocities are interpolated onto the grid by the moving-least-
squares fit of :func:`isph.operators.interpolate` (the one the probes and
the cavity centrelines use: exact for quadratic fields) from every particle.
A :class:`~isph.flow.simulation.Simulation` gives its wall particles their no-slip
ghost velocities (:func:`isph.flow.projection.ghost_field`), so the field runs
smoothly through the wall faces; a frame read from a file has only the walls'
own velocities (0, or the lid's), which is what a frame holds.  Grid points
farther than 1.5 spacings from every fluid particle (outside the fluid: the air
over a dam break) are left out (NaN), and so are those with too few particles
for the fit or a fit faster than 1.25 times the fastest particle (a one-sided
neighbourhood at a free surface can send the quadratic fit far off).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import InputError
from .canvas import save_png
from .particles import (
    WALL_COLOUR,
    add_discs,
    field_label,
    load_frame,
    panel_figure,
    value_range,
)

__all__ = ["GridVelocity", "plot_streamlines", "velocity_on_grid"]

#: grid points farther than this many spacings from every fluid particle are off the fluid
NEAR_FLUID = 1.5
#: grid speeds above this many times the fastest particle's are dropped (a bad fit)
OVERSHOOT = 1.25
#: h / dx of a frame read from a file (the scene's default, isph.flow.scene.Scene.h_factor)
H_FACTOR = 1.3


@dataclass(frozen=True)
class GridVelocity:
    """Velocity on a regular grid: ``u[j, i]``, ``v[j, i]`` at (``x[i]``, ``y[j]``),
    NaN off the fluid."""

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.u, self.v)


def velocity_on_grid(
    source: Any,
    *,
    resolution: int | None = None,
    h: float | None = None,
    bounds: tuple[Sequence[float], Sequence[float]] | None = None,
) -> GridVelocity:
    """Interpolate a 2D frame's particle velocities onto a regular grid.

    Parameters
    ----------
    source : Simulation, .vtu path, ParticleSet, (points, fields) or ParticleFrame
        A Simulation's wall particles carry their ghost velocities; any other
        source's walls, their ``velocity`` field.
    resolution : int, optional
        Grid points along the longer side (default: two per particle spacing,
        between 32 and 120).
    h : float, optional
        Smoothing length of the fit (default: the scene's, or 1.3 spacings).
    bounds : (lo, hi), optional
        Grid box (default: the fluid particles' box, half a spacing wider).

    Returns
    -------
    GridVelocity
    """
    from scipy.spatial import cKDTree

    from ...operators import interpolate

    frame = load_frame(source)
    if frame.dim != 2:
        raise InputError(f"velocity_on_grid works on 2D frames; this one is {frame.dim}D")
    scene, physics = getattr(source, "scene", None), getattr(source, "physics", None)
    if scene is not None and physics is not None:
        from ...flow.projection import ghost_field

        velocity = ghost_field(source.particles, scene, physics)
        h = h or scene.h
    else:
        if "velocity" not in frame.fields:
            frame.values("velocity")  # names the fields the frame has
        velocity = np.asarray(frame.fields["velocity"], dtype=float)
    dx, fluid = frame.spacing, frame.fluid
    h = h or H_FACTOR * dx
    if bounds is None:
        f = frame.points[fluid]
        bounds = (f.min(axis=0) - 0.5 * dx, f.max(axis=0) + 0.5 * dx)
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    extent = hi - lo
    n = resolution or int(np.clip(2 * extent.max() / dx, 32, 120))
    step = extent.max() / (n - 1)
    x = np.linspace(lo[0], hi[0], max(2, round(extent[0] / step) + 1))
    y = np.linspace(lo[1], hi[1], max(2, round(extent[1] / step) + 1))
    query = np.stack(np.meshgrid(x, y), axis=-1).reshape(-1, 2)
    uv = np.full((len(query), 2), np.nan)
    reach = NEAR_FLUID * dx
    near = cKDTree(frame.points[fluid]).query(query, distance_upper_bound=reach)[0] <= reach
    if near.any():
        uv[near] = interpolate(frame.points, query[near], velocity[:, :2], h)
    # a fit on a one-sided neighbourhood (a free surface) can overshoot wildly: drop it
    bound = OVERSHOOT * np.linalg.norm(velocity[:, :2], axis=1).max()
    uv[np.linalg.norm(uv, axis=1) > bound] = np.nan
    shape = (len(y), len(x))
    return GridVelocity(x, y, uv[:, 0].reshape(shape), uv[:, 1].reshape(shape))


def plot_streamlines(
    source: Any,
    path: str | os.PathLike[str] | None = None,
    *,
    title: str | None = None,
    resolution: int | None = None,
    density: float = 1.4,
    cmap: str = "viridis",
    size: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Any:
    """The speed of the interpolated velocity with its streamlines (2D); a PNG if `path`.

    The field is :func:`velocity_on_grid`'s, its colours span 0 to the fastest
    particle (a lid's speed included: a fit's overshoot at a corner saturates);
    wall particles are drawn as grey discs over it.

    Returns
    -------
    matplotlib.figure.Figure
    """
    frame = load_frame(source)
    grid = velocity_on_grid(source, resolution=resolution)
    lo, hi = frame.bounds()
    fig, (ax,), cax = panel_figure(1, (hi[0] - lo[0], hi[1] - lo[1]), size=size, dpi=dpi)
    # the colours span the particles' speeds (a lid's included); a fit's overshoot saturates
    top = value_range([frame], "velocity", walls=True)[1] if "velocity" in frame.fields else None
    image = ax.pcolormesh(grid.x, grid.y, np.ma.masked_invalid(grid.speed), shading="gouraud",
                          cmap=cmap, vmin=0.0, vmax=top)  # fmt: skip
    ax.streamplot(grid.x, grid.y, np.ma.masked_invalid(grid.u), np.ma.masked_invalid(grid.v),
                  density=density, color="white", linewidth=0.7, arrowsize=0.8)  # fmt: skip
    walls = ~frame.fluid
    if walls.any():  # over the field, which reaches the wall faces
        add_discs(ax, frame.points[walls], frame.spacing, facecolors=WALL_COLOUR, zorder=3)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal")
    ax.tick_params(labelsize=8)
    if title is None:
        title = "streamlines" + ("" if frame.time is None else f", t = {frame.time:.3g}")
    ax.set_title(title, fontsize=10)
    fig.colorbar(image, cax=cax).set_label(f"{field_label('speed')}, interpolated")
    if path is not None:
        save_png(fig, path)
    return fig
