"""Tests for isph.apps.figures: particle renders, streamlines, strips, animations and line plots,
read back as images."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread
from tiny_scenes import poiseuille, taylor_green

from isph.apps.figures import (
    ParticleFrame,
    animate,
    figure_image,
    load_frame,
    particle_figure,
    plot_comparison,
    plot_history,
    plot_profile,
    plot_streamlines,
    plot_strip,
    render_field,
    run_figures,
    velocity_on_grid,
)
from isph.errors import InputError
from isph.flow.driver import Driver
from isph.flow.run_output import RunOutput
from isph.flow.simulation import Simulation
from isph.io import FrameWriter, read_pvd
from isph.particles import FLUID, WALL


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


# --- particles as discs, streamlines, strips and animations -----------------------------------


def lattice(n: int, spacing: float, layers: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A square lattice of n x n fluid centres in [0, n spacing]^2 and `layers` wall layers
    around it: (points, kind)."""
    c = (np.arange(-layers, n + layers) + 0.5) * spacing
    x, y = (a.ravel() for a in np.meshgrid(c, c))
    inside = (x > 0) & (x < n * spacing) & (y > 0) & (y < n * spacing)
    return np.c_[x, y], np.where(inside, FLUID, WALL).astype(np.int8)


def test_discs_are_one_spacing_across():
    # centres 0.2 apart, volume 0.1^2: discs 0.1 across with gaps between them
    points, kind = lattice(5, 0.2)
    volume = np.full(25, 0.01)
    frame = ParticleFrame(points, {"speed": points[:, 0], "kind": kind, "volume": volume})
    assert frame.spacing == pytest.approx(0.1)
    fig = particle_figure([frame], "speed")
    image = figure_image(fig)
    ax = fig.axes[0]
    box = ax.get_window_extent()
    px_per_unit = box.width / np.ptp(ax.get_xlim())
    # the image row through the centres of the lowest row of discs, inside the axes
    _, y = ax.transData.transform((0.1, 0.1))
    row = image[image.shape[0] - round(y), round(box.x0) + 2 : round(box.x1) - 2]
    inked = (row < 250).any(axis=1).astype(int)
    edges = np.flatnonzero(np.diff(np.r_[0, inked, 0]))
    runs = edges[1::2] - edges[::2]
    assert len(runs) == 5  # five separate discs
    np.testing.assert_allclose(runs, 0.1 * px_per_unit, atol=2.0)
    # without a volume field the spacing is the nearest-neighbour distance
    assert ParticleFrame(points, {"speed": points[:, 0]}).spacing == pytest.approx(0.2)


def test_render_is_the_domain_not_a_blank_page():
    sim = Simulation(poiseuille())
    fig = particle_figure([load_frame(sim)], "speed")
    image = figure_image(fig)
    box = fig.axes[0].get_window_extent()
    h = image.shape[0]
    panel = image[int(h - box.y1) : int(h - box.y0), int(box.x0) : int(box.x1)]
    # the axes fill most of the figure, the discs most of the axes (pi/4 on a lattice)
    assert box.width * box.height > 0.55 * image.shape[0] * image.shape[1]
    assert (panel < 250).any(axis=2).mean() > 0.7
    # odd pixel sizes are honoured, the colour bar is labelled with the unit
    assert render_field(sim, "speed", window_size=(333, 251)).shape == (251, 333, 3)
    assert fig.axes[1].get_ylabel() == "speed [m/s]"


def test_render_3d_spheres_fill_the_view():
    c = np.arange(10) * 0.1 + 0.05
    points = np.stack([a.ravel() for a in np.meshgrid(c, c, c)], axis=1)
    kind = np.where(points[:, 2] > 0.9, WALL, FLUID).astype(np.int8)  # the top layer, in view
    fields = {"speed": points[:, 0], "kind": kind, "volume": np.full(len(points), 1e-3)}
    image = render_field((points, fields), "speed", window_size=(400, 300), fluid_only=False)
    assert image.shape == (300, 400, 3)
    assert (image < 250).any(axis=2).mean() > 0.3  # spheres one spacing across, not dots
    hidden = render_field((points, fields), "speed", window_size=(400, 300))  # 3D: no walls

    def grey(im: np.ndarray) -> int:
        rgb = im.reshape(-1, 3).astype(int)
        neutral = np.ptp(rgb, axis=1) < 6
        return int((neutral & (rgb.min(axis=1) > 110) & (rgb.max(axis=1) < 235)).sum())

    assert grey(image) > grey(hidden) + 1000


def test_interpolated_velocity_of_a_solid_body_rotation():
    points, kind = lattice(20, 0.05, layers=3)
    omega = 2.0
    rotation = omega * np.c_[-(points[:, 1] - 0.5), points[:, 0] - 0.5]
    grid = velocity_on_grid((points, {"velocity": rotation, "kind": kind}), resolution=25)
    X, Y = np.meshgrid(grid.x, grid.y)
    assert grid.x[0] == pytest.approx(0.0) and grid.x[-1] == pytest.approx(1.0)
    assert np.isfinite(grid.u).all() and np.isfinite(grid.v).all()
    np.testing.assert_allclose(grid.u, -omega * (Y - 0.5), atol=1e-9)
    np.testing.assert_allclose(grid.v, omega * (X - 0.5), atol=1e-9)
    fig = plot_streamlines((points, {"velocity": rotation, "kind": kind}), resolution=25)
    assert fig.axes[0].collections  # walls, and the streamlines


def test_a_simulation_interpolates_with_its_ghost_velocities():
    from isph.flow.projection import ghost_field

    sim = Simulation(poiseuille())
    ps = sim.particles
    ps.v[ps.fluid] = np.c_[4 * ps.x[ps.fluid, 1] * (1 - ps.x[ps.fluid, 1]), 0 * ps.x[ps.fluid, 0]]
    ghosts = ghost_field(ps, sim.scene, sim.physics)
    frame = (ps.x, {"velocity": ghosts, "kind": ps.kind, "volume": ps.volume})
    a = velocity_on_grid(sim, resolution=17)
    b = velocity_on_grid(frame, resolution=17, h=sim.scene.h)
    np.testing.assert_array_equal(a.u, b.u)
    walls_at_rest = velocity_on_grid((ps.x, {**frame[1], "velocity": ps.v}), resolution=17)
    assert not np.allclose(a.u, walls_at_rest.u)  # the walls' own velocity is another field


def write_series(folder, times=(0.0, 0.1, 0.2, 0.3, 0.4)) -> None:
    """A run folder with one frame per time: a lattice drifting right, walls below."""
    points, kind = lattice(8, 0.125, layers=1)
    frames = FrameWriter(folder, "particles")
    for t in times:
        x = points + np.where(kind[:, None] == FLUID, [t, 0.0], 0.0)
        v = np.where(kind[:, None] == FLUID, [1.0 + t, 0.0], 0.0)
        frames.write(t, x, {"velocity": v, "speed": np.abs(v[:, 0]), "kind": kind})


def test_strip_has_one_panel_per_snapshot(tmp_path):
    write_series(tmp_path)
    fig = plot_strip(tmp_path, tmp_path / "strip.png", count=3, time_label=lambda t: f"T = {t:g}")
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["T = 0", "T = 0.2", "T = 0.4"]
    assert len(fig.axes) == 4  # and one colour bar
    assert {ax.collections[-1].get_clim() for ax in panels} == {(1.0, 1.4)}  # one colour scale
    assert {ax.get_xlim() for ax in panels} == {panels[0].get_xlim()}  # one region
    assert imread(tmp_path / "strip.png").shape[1] > 2 * imread(tmp_path / "strip.png").shape[0]


def test_animation_has_one_image_per_frame(tmp_path, monkeypatch):
    from PIL import Image

    write_series(tmp_path)
    with pytest.warns(UserWarning, match="no frame series"):
        assert run_figures(tmp_path / "elsewhere") == []
    paths = run_figures(tmp_path, strip=2)
    assert [p.name for p in paths] == ["animation_speed.gif", "strip_speed.png"]
    with Image.open(paths[0]) as gif:
        assert gif.n_frames == len(read_pvd(tmp_path / "particles.pvd")) == 5
        assert gif.info["duration"] == 250
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(InputError, match="ffmpeg"):
        animate(tmp_path, path=tmp_path / "a.mp4")
    with pytest.raises(InputError, match="gif or mp4"):
        animate(tmp_path, path=tmp_path / "a.avi")


def test_isph_figures_command(tmp_path, capsys):
    from isph.apps.cli import main

    write_series(tmp_path, times=(0.0, 0.5))
    assert main(["figures", str(tmp_path), "--strip", "2", "--field", "velocity"]) == 0
    assert (tmp_path / "animation_velocity.gif").is_file()
    assert (tmp_path / "strip_velocity.png").is_file()
    assert main(["figures", str(tmp_path / "none")]) == 2
    assert "no frame series" in capsys.readouterr().err
