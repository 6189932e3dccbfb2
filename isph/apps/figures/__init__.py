"""Figures of a run: particle renders, streamlines, snapshot strips, animations, line plots.

One plotting stack: every figure is a matplotlib ``Figure`` on its own Agg
canvas (:mod:`isph.apps.figures.canvas`; no pyplot, no display), the study plots
of :mod:`isph.apps.studies.plots` included.  Only 3D particle renders use pyvista
(:mod:`isph.apps.figures.spheres` says why).

* :func:`render_field`: particles as filled discs one spacing across,
  coloured by a field (walls grey), the image fitted to the domain;
* :func:`plot_streamlines`: the velocity interpolated onto a grid
  (:func:`velocity_on_grid`), its speed and streamlines;
* :func:`plot_strip`, :func:`animate`, :func:`run_figures`: snapshots side by
  side and a GIF of a run's frames (``isph figures RUN_DIR``);
* :func:`plot_comparison`, :func:`plot_panels`, :func:`plot_profile`,
  :func:`plot_history`: lines against reference data; :func:`plot_energy`: a run's
  energy books.
"""

from .canvas import figure_image, new_figure, save_image, save_png, subplots
from .flow import GridVelocity, plot_streamlines, velocity_on_grid
from .lines import Curve, plot_comparison, plot_energy, plot_history, plot_panels, plot_profile
from .particles import (
    WALL_COLOUR,
    ParticleFrame,
    add_discs,
    draw_particles,
    field_label,
    load_frame,
    panel_figure,
    particle_fields,
    particle_figure,
    render_field,
    value_range,
)
from .series import animate, energy_figure, plot_strip, run_figures, run_frames

__all__ = [
    "WALL_COLOUR",
    "Curve",
    "GridVelocity",
    "ParticleFrame",
    "add_discs",
    "animate",
    "draw_particles",
    "energy_figure",
    "field_label",
    "figure_image",
    "load_frame",
    "new_figure",
    "panel_figure",
    "particle_fields",
    "particle_figure",
    "plot_comparison",
    "plot_energy",
    "plot_history",
    "plot_panels",
    "plot_profile",
    "plot_streamlines",
    "plot_strip",
    "render_field",
    "run_figures",
    "run_frames",
    "save_image",
    "save_png",
    "subplots",
    "value_range",
    "velocity_on_grid",
]
