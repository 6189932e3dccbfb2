"""Tests for isph.figures: off-screen renderings and line plots, read back as PNG files."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread
from tiny_scenes import poiseuille, taylor_green

from isph.driver import Driver
from isph.errors import InputError
from isph.figures import plot_comparison, plot_history, plot_profile, render_field
from isph.io import read_pvd
from isph.output import RunOutput
from isph.simulation import Simulation


def test_render_a_frame_off_screen(tmp_path):
    sim = Simulation(taylor_green(t_end=0.05))
    out = RunOutput(tmp_path, every=0.05)
    Driver(sim, out, progress=False).run()
    frame = tmp_path / read_pvd(out.pvd_path)[-1].file
    image = render_field(frame, "speed", tmp_path / "speed.png", window_size=(320, 240))
    png = imread(tmp_path / "speed.png")
    assert png.shape[:2] == (240, 320) and image.shape == (240, 320, 3)
    np.testing.assert_array_equal((png[..., :3] * 255).round().astype(np.uint8), image)
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 20  # particles in a colour map, a colour bar, the background
    # white background, and coloured (not grey) particles in the middle of the domain
    assert (image[0, 0] == 255).all()
    centre = image[100:140, 120:200].reshape(-1, 3).astype(int)
    assert (np.ptp(centre, axis=1) > 30).any()


def test_render_walls_grey_and_vectors_by_magnitude(tmp_path):
    sim = Simulation(poiseuille())
    sim.particles.v[sim.particles.fluid] = np.array([0.0, 1.0])  # |v| = 1 everywhere
    a = render_field(sim, "velocity", window_size=(200, 300))
    b = render_field(sim, "velocity", window_size=(200, 300), fluid_only=True)
    assert a.shape == (300, 200, 3)
    # the wall layers are drawn (grey pixels) only when walls are shown
    grey = lambda im: ((np.ptp(im.reshape(-1, 3).astype(int), axis=1) < 8)  # noqa: E731
                       & (im.reshape(-1, 3) < 200).all(axis=1)).sum()  # fmt: skip
    assert grey(a) > grey(b) + 100


def test_render_names_the_fields_it_has():
    with pytest.raises(InputError, match="pressure"):
        render_field(Simulation(poiseuille()), "vorticity")
    with pytest.raises(InputError, match="source must be"):
        render_field(42)


def test_line_plots_hold_the_data(tmp_path):
    y = np.linspace(0, 1, 11)
    u = 4 * y * (1 - y)
    fig = plot_profile(tmp_path / "profile.png", y, u, (y[::2], u[::2]), axes=("y", "u / U"))
    assert imread(tmp_path / "profile.png").shape[:2] == (450, 600)
    line, ref = fig.axes[0].lines
    np.testing.assert_array_equal(line.get_xdata(), u)  # vertical profile: u along x
    np.testing.assert_array_equal(line.get_ydata(), y)
    np.testing.assert_array_equal(ref.get_ydata(), y[::2])
    assert ref.get_linestyle() == "None" and fig.axes[0].get_xlabel() == "u / U"
    t = np.linspace(0, 1, 20)
    fig = plot_history(tmp_path / "energy.png", t, np.exp(-t), (t, np.exp(-t)), logy=True)
    assert fig.axes[0].get_yscale() == "log" and fig.axes[0].lines[1].get_linestyle() == "--"
    fig = plot_comparison(tmp_path / "c.png", {"a": (t, t), "b": (t, 2 * t)}, size=(4, 3), dpi=50)
    assert imread(tmp_path / "c.png").shape[:2] == (150, 200)
    assert [ln.get_label() for ln in fig.axes[0].lines] == ["a", "b"]
