"""3D particles as spheres, rendered by pyvista (VTK) off screen.

A projection of discs in matplotlib would sort and hide nothing, so 3D frames
go to VTK: each particle a sphere as wide on screen as the particle spacing.
VTK is told to use an EGL render window
(``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``, set before pyvista is first
imported, unless the environment already sets it), which needs no X display:
on a headless machine with Mesa's EGL (llvmpipe, software) or a GPU driver's
EGL it renders straight into an off-screen buffer.  Where EGL is missing, set
``VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow`` (OSMesa) or run under
``xvfb-run`` with ``VTK_DEFAULT_OPENGL_WINDOW=vtkXOpenGLRenderWindow``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from .frames import WALL_COLOUR, ParticleFrame, field_label, value_range

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

__all__ = ["render_spheres"]


def render_spheres(
    frame: ParticleFrame,
    field: str,
    window_size: tuple[int, int],
    *,
    walls: bool,
    cmap: str,
    clim: tuple[float, float] | None,
    title: str,
    bounds: tuple[Sequence[float], Sequence[float]] | None,
) -> np.ndarray:
    """Render a 3D frame off screen: spheres one spacing across, fluid ones coloured by
    `field` within `clim` (default its range), walls grey if `walls`, an isometric
    view of `bounds` (default the box of what is drawn), a colour bar, `title`.

    Returns
    -------
    ndarray (height, width, 3) of uint8
    """
    import pyvista

    points, values, fluid = frame.points, frame.values(field), frame.fluid
    label = field_label(field, frame)
    plotter = pyvista.Plotter(off_screen=True, window_size=list(window_size))
    try:
        plotter.set_background("white")
        cloud = pyvista.PolyData(points[fluid])
        cloud.point_data[label] = values[fluid]
        style = {"render_points_as_spheres": True, "point_size": 5.0}
        bar = {"title": label, "color": "black", "vertical": True, "fmt": "%.3g",
               "position_x": 0.85, "position_y": 0.1, "height": 0.8}  # fmt: skip
        clim = clim or value_range([frame], field)
        actors = [
            plotter.add_mesh(
                cloud, scalars=label, cmap=cmap, clim=clim, scalar_bar_args=bar, **style
            )
        ]
        if walls and (~fluid).any():
            actors.append(plotter.add_mesh(pyvista.PolyData(points[~fluid]), color=WALL_COLOUR,
                                           **style))  # fmt: skip
        plotter.add_text(title, position="upper_left", font_size=10, color="black")
        plotter.view_isometric()
        lo, hi = bounds if bounds is not None else frame.bounds(walls)
        plotter.reset_camera(bounds=[lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
        camera = plotter.camera
        camera.zoom(0.8)  # room for the colour bar, the title, the nearest spheres
        # a sphere as wide on screen as the particle spacing
        per_unit = window_size[1] / (
            2 * camera.distance * np.tan(np.radians(camera.view_angle) / 2)
        )
        size = max(1.0, frame.spacing * per_unit)
        for actor in actors:
            actor.GetProperty().SetPointSize(size)
        return plotter.screenshot(None, return_img=True)
    finally:
        plotter.close()
