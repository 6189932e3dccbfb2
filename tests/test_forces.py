"""Forces of the fluid on solids (isph.flow.forces) against closed forms: Archimedes
on submerged bodies, the wall shear of a steady Poiseuille channel between two solid
half-planes; the fits exact for the polynomials they claim; the records, the CSV and
figure, the surfaces written for ParaView."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import pyvista as pv
from test_solids import G, sloped_tank

from isph.apps.figures.series import forces_outputs
from isph.flow.forces import polynomial_fit, surface_quadrature
from isph.flow.records import record_columns, records_from_columns
from isph.flow.run_output import RunOutput
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.flow.solids import Solid
from isph.shapes import Box, HalfPlane, Polygon, Sphere

RNG = np.random.default_rng(5)


def test_the_fits_are_exact_for_their_polynomials():
    x = RNG.random((400, 2))
    probes = np.array([[0.5, 0.5], [0.05, 0.5], [0.5, -0.02]])  # inside, beside, beyond
    linear = 3.0 + 2.0 * x[:, 0] - 5.0 * x[:, 1]
    quadratic = linear + 4.0 * x[:, 0] * x[:, 1] - 7.0 * x[:, 1] ** 2
    exact_l = 3.0 + 2.0 * probes[:, 0] - 5.0 * probes[:, 1]
    exact_q = exact_l + 4.0 * probes[:, 0] * probes[:, 1] - 7.0 * probes[:, 1] ** 2
    fit, reached = polynomial_fit(probes, x, linear, 0.2)
    assert reached.all() and np.allclose(fit[:, 0], exact_l, atol=1e-10)
    fit, _ = polynomial_fit(probes, x, quadratic, 0.2, order=2)
    assert np.allclose(fit[:, 0], exact_q, atol=1e-9)
    fit, _ = polynomial_fit(probes, x, quadratic, 0.2, order=1)
    assert np.abs(fit[:, 0] - exact_q).max() > 1e-4  # a linear fit misses the curvature
    far, reached = polynomial_fit(np.array([[5.0, 5.0]]), x, linear, 0.2)
    assert not reached[0] and far[0, 0] == 0.0


def _tank_with_bodies():
    """The sloped tank at rest with its submerged box (3 rows or more from the surface:
    nearer, the fluid does not keep still, test_solids)."""
    scene = sloped_tank(16, obstacle=True)
    H = 0.5
    scene.initial_pressure = lambda x: scene.rho0 * G * (H - x[:, 1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Simulation(scene)


def _flat_tank_with_a_disk():
    H = 0.625  # 10 rows
    scene = Scene(
        name="disk", dim=2, dx=1.0 / 16, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, H))], walls=("x-", "x+", "y-"),
        solids=[Solid(Sphere((0.5, 0.3), 0.1), name="disk")],
        effects={"gravity": {"g": (0.0, -G)}, "free_surface": {}}, rho0=1000.0,
        initial_pressure=lambda x: 1000.0 * G * (H - x[:, 1]), time=TimeSettings(t_end=1.0),
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return Simulation(scene)


def test_a_submerged_body_feels_archimedes():
    """At rest in a hydrostatic tank: the pressure force on a body is rho g A upward
    (A the area inside its boundary cells: the exact box, the disk's polygon) and
    nothing sideways or viscous; the slope carries the weight above it."""
    for make, name in ((_tank_with_bodies, "obstacle"), (_flat_tank_with_a_disk, "disk")):
        sim = make()
        for _ in range(3):
            rec = sim.step()
        ps = sim.particles
        assert np.abs(ps.v[ps.fluid]).max() < 1e-10  # at rest: the pressure is hydrostatic
        k = [s.label(i) for i, s in enumerate(sim.scene.solids)].index(name)
        v, _ = sim.scene.solids[k].shape.boundary(0.5 * sim.scene.dx)
        area = 0.5 * abs(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        rho = sim.scene.rho0
        assert rec.forces[f"{name}.pressure.y"] == pytest.approx(rho * G * area, rel=1e-9)
        assert abs(rec.forces[f"{name}.pressure.x"]) < 1e-9 * rho * G * area
        assert rec.forces[f"{name}.viscous.x"] == 0.0  # no viscosity named
    assert area == pytest.approx(math.pi * 0.1**2, rel=0.01)  # the disk: 32 sides or more
    assert _tank_with_bodies().step().forces["slope.pressure.y"] < 0  # pressed down


def channel(nx: int, t_end: float) -> Scene:
    """Poiseuille flow driven by a body force g between two solid half-planes 1 apart,
    periodic along x: at steady state u = g y (1 - y) / (2 nu), the wall shear
    mu g / (2 nu) * nu = rho g / 2 on each wall (per unit length)."""
    dx = 1.0 / nx
    return Scene(
        name="channel", dim=2, dx=dx, domain=((0.0, -3 * dx), (1.0, 1.0 + 3 * dx)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        solids=[Solid(HalfPlane((0.0, 0.0), (0.0, 1.0)), name="floor"),
                Solid(HalfPlane((0.0, 1.0), (0.0, -1.0)), name="roof")],
        effects={"gravity": {"g": (0.8, 0.0)}, "viscosity": {"nu": 0.1},
                 "periodic": {"axes": ["x"]}},
        time=TimeSettings(t_end=t_end),
    ).check()  # fmt: skip


def test_the_wall_shear_of_a_steady_channel_is_the_body_force():
    """Measured: 0.4001 (nx 10) and 0.40003 (nx 20) of 0.4 per wall at t = 8 (the
    transient decays as exp(-pi^2 nu t): 4e-4 left); the profile within 1e-4 of u_max."""
    sim = Simulation(channel(10, 8.0))
    while sim.t < 8.0 * (1 - 1e-12):
        rec = sim.step()
    ps = sim.particles
    y, u = ps.x[ps.fluid, 1], ps.v[ps.fluid, 0]
    exact = 0.8 / (2 * 0.1) * y * (1 - y)
    assert np.abs(u - exact).max() < 1e-3 * exact.max()
    for wall in ("floor", "roof"):
        assert rec.forces[f"{wall}.viscous.x"] == pytest.approx(0.4, rel=0.005)
        assert abs(rec.forces[f"{wall}.viscous.y"]) < 1e-3
        assert rec.forces[f"{wall}.pressure.x"] == 0.0  # no pressure gradient along x
    # the cells of a periodic wall span exactly one period
    assert sim.surfaces[0].weights.sum() == pytest.approx(1.0)


def test_forces_are_recorded_written_and_plotted(tmp_path):
    sim = _tank_with_bodies()
    out = RunOutput(tmp_path, every=1e-3).attach(sim)
    for _ in range(2):
        sim.step()
    again = records_from_columns(record_columns(sim.records))
    assert again[-1].forces == sim.records[-1].forces
    paths = forces_outputs(tmp_path, sim.records)
    header = (tmp_path / "forces.csv").read_text().splitlines()[0]
    assert "obstacle.pressure.y" in header and "obstacle.moment" in header
    assert (tmp_path / "forces.png").stat().st_size > 0 and len(paths) == 2
    # each solid's surface beside the frames, its length the perimeter
    box = pv.read(tmp_path / "solids" / "obstacle.vtp")
    assert box.compute_cell_sizes(length=True)["Length"].sum() == pytest.approx(0.6)
    assert out.pvd_path is not None


def test_contoured_surfaces_close_and_follow_the_shape():
    """Shapes without an exact boundary (a 3D sphere, a difference) are contoured: the
    cells' area approaches the surface's and their normals point out."""
    lo, hi = np.full(3, -2.0), np.full(3, 2.0)
    q = surface_quadrature(Sphere((0.0, 0.0, 0.0), 1.0), lo, hi, 0.1)
    assert q.weights.sum() == pytest.approx(4 * math.pi, rel=0.01)
    assert np.all((q.normals * q.points).sum(axis=1) > 0)
    notch = Box((0.0, 0.0), (1.0, 1.0)) - Polygon([(0.3, 1.1), (0.5, 0.5), (0.7, 1.1)])
    q2 = surface_quadrature(notch, np.full(2, -1.0), np.full(2, 2.0), 0.02)
    assert q2.weights.sum() == pytest.approx(4.0 - 1 / 3 + 2 * math.hypot(0.2, 0.6) * 5 / 6,
                                             rel=0.01)  # fmt: skip
