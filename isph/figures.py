"""Figures of a run: off-screen renderings of a particle field, line plots against references.

Renderings use pyvista (VTK) off screen.  VTK is told to use an EGL render
window (``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``, set before pyvista
is first imported, unless the environment already sets it), which needs no X
display: on a headless machine with Mesa's EGL (llvmpipe, software) or a GPU
driver's EGL it renders straight into an off-screen buffer.  Where EGL is
missing, set ``VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow`` (OSMesa)
or run under ``xvfb-run`` with ``VTK_DEFAULT_OPENGL_WINDOW=vtkXOpenGLRenderWindow``.

Line plots use matplotlib's Agg canvas directly (no pyplot, so no global
backend is changed and no window opens).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import InputError
from .particles import FLUID, ParticleSet

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

__all__ = [
    "particle_fields",
    "plot_comparison",
    "plot_history",
    "plot_panels",
    "plot_profile",
    "render_field",
]

Curve = tuple[Sequence[float], Sequence[float]]


def particle_fields(ps: ParticleSet) -> dict[str, np.ndarray]:
    """The fields a frame holds (without the neighbour count), from a particle set."""
    out = {
        "velocity": ps.v, "speed": np.linalg.norm(ps.v, axis=1), "pressure": ps.p,
        "density": ps.rho, "mass": ps.m, "volume": ps.volume, "kind": ps.kind,
        "wall": ps.wall, "normal": ps.normal,
    }  # fmt: skip
    out.update({k: np.asarray(v) for k, v in ps.extra.items() if k not in out})
    return out


def _points_and_fields(source: Any) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(points (n, 3), fields) from a .vtu path, a ParticleSet, a Simulation or a pair."""
    if isinstance(source, str | os.PathLike):
        from .io import read_frame

        return read_frame(source)
    ps = getattr(source, "particles", source)
    if isinstance(ps, ParticleSet):
        x, fields = ps.x, particle_fields(ps)
    elif isinstance(source, tuple) and len(source) == 2:
        x, fields = np.asarray(source[0], dtype=float), dict(source[1])
    else:
        raise InputError(
            "source must be a .vtu path, a ParticleSet, a Simulation or (points, fields); "
            f"got {type(source).__name__}"
        )
    pts = np.zeros((x.shape[0], 3))
    pts[:, : x.shape[1]] = x
    return pts, fields


def render_field(
    source: Any,
    field: str = "speed",
    path: str | os.PathLike[str] | None = None,
    *,
    window_size: tuple[int, int] = (800, 600),
    fluid_only: bool | None = None,
    cmap: str = "viridis",
    clim: tuple[float, float] | None = None,
    title: str | None = None,
) -> np.ndarray:
    """Render particles coloured by `field`, off screen; write a PNG if `path` is given.

    Parameters
    ----------
    source : path of a .vtu frame, ParticleSet, Simulation, or (points, fields)
    field : str
        A point-data name; a vector field is shown by its magnitude.  Fluid
        particles are coloured, wall particles drawn grey unless
        `fluid_only` (default: walls shown in 2D, hidden in 3D, where they
        would hide the fluid).
    path : str or os.PathLike, optional
        PNG file to write.
    window_size : (width, height)
        Image size in pixels.

    Returns
    -------
    ndarray (height, width, 3) of uint8
        The image.
    """
    import pyvista

    points, fields = _points_and_fields(source)
    if field not in fields:
        raise InputError(f"field {field!r} is not in the frame; it has: {', '.join(fields)}")
    values = np.asarray(fields[field], dtype=float)
    if values.ndim == 2:
        values = np.linalg.norm(values, axis=1)
    kind = np.asarray(fields.get("kind", np.zeros(len(points))))
    fluid = kind == FLUID
    flat = bool(np.all(points[:, 2] == points[0, 2]))
    label = title or (f"{field} magnitude" if np.ndim(fields[field]) == 2 else field)

    plotter = pyvista.Plotter(off_screen=True, window_size=list(window_size))
    try:
        plotter.set_background("white")
        cloud = pyvista.PolyData(points[fluid])
        cloud.point_data[label] = values[fluid]
        style = {"render_points_as_spheres": True, "point_size": 5.0}
        bar = {"title": label, "color": "black", "vertical": True, "fmt": "%.3g",
               "position_x": 0.8, "position_y": 0.1, "height": 0.8}  # fmt: skip
        actors = [
            plotter.add_mesh(
                cloud, scalars=label, cmap=cmap, clim=clim, scalar_bar_args=bar, **style
            )
        ]
        if not (fluid_only if fluid_only is not None else not flat) and (~fluid).any():
            actors.append(plotter.add_mesh(pyvista.PolyData(points[~fluid]), color="grey", **style))
        if flat:
            plotter.view_xy()
            plotter.enable_parallel_projection()
        else:
            plotter.view_isometric()
        plotter.reset_camera()
        camera = plotter.camera
        camera.zoom(0.8)  # room for the colour bar
        # a point as wide on screen as the particle spacing
        if flat:
            per_unit = window_size[1] / (2 * camera.parallel_scale)
        else:
            per_unit = window_size[1] / (
                2 * camera.distance * np.tan(np.radians(camera.view_angle / 2))
            )
        size = max(1.0, 0.85 * _spacing(points) * per_unit)
        for actor in actors:
            actor.GetProperty().SetPointSize(size)
        image = plotter.screenshot(None, return_img=True)
    finally:
        plotter.close()
    if path is not None:
        _write_png(path, image)
    return image


def _spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance (on a sample of at most 2000 points)."""
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 1.0
    sample = points[:: max(1, len(points) // 2000)]
    d, _ = cKDTree(points).query(sample, k=2)
    return float(np.median(d[:, 1])) or 1.0


def _write_png(path: str | os.PathLike[str], image: np.ndarray) -> None:
    from matplotlib.image import imsave

    from .io import atomic_write

    with atomic_write(path) as tmp:
        imsave(tmp, image, format="png")


# --- line plots ------------------------------------------------------------------------------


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
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .io import atomic_write

    fig = Figure(figsize=size or (5.0 * len(panels), 4.5), dpi=dpi)
    FigureCanvasAgg(fig)
    for k, panel in enumerate(panels):
        _draw(fig.add_subplot(1, len(panels), k + 1), **panel)
    fig.tight_layout()
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format="png")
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
