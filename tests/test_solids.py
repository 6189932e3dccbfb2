"""Solids of any shape (isph.flow.solids) in the projection, on assembled matrices as
in test_projection: the step cannot amplify, the gradient of a constant vanishes,
C u + c_B = 0 after a step, a tank at rest with an inclined floor and a submerged
obstacle stays at rest; the wall particles are the shape's band and the errors name
the solid."""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import pytest
from test_projection import operators, step_matrix

from isph.errors import InputError
from isph.flow.build import check_particles
from isph.flow.projection import step_operators
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.flow.solids import SOLID_BASE, Solid
from isph.flow.walls import keep_inside, mirror_offsets
from isph.geometry import lattice
from isph.shapes import Box, HalfPlane, Polygon, Sphere

G = 9.81
NOTCH = [(0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.5, 0.45), (0.3, 0.7)]  # concave


def _quiet(make):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the fluid trimmed around the solid
        return make()


def boxed(solid: Solid, nx: int = 10, **kw) -> Scene:
    """A closed unit box with a moving lid and one solid inside."""
    return Scene(
        name="boxed", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("x-", "x+", "y-", "y+"),
        solids=[solid], time=TimeSettings(t_end=1.0),
        effects={"viscosity": {"nu": 0.01}, "moving_walls": {"velocity": {"y+": (1.0, 0.0)}}},
        **kw,
    )  # fmt: skip


def sloped_tank(nx: int = 10, obstacle: bool = False) -> Scene:
    """A tank of depth 0.5 over a floor inclined at 1 in 5 (0.45 deep at x = 0, 0.25 at
    x = 1), free surface, gravity; the obstacle 0.2 below the surface (a layer of two
    particles or fewer between a free surface and a wall does not keep still, solid or
    box: docs/simulator.md)."""
    solids = [Solid(HalfPlane((0.0, 0.05), (-1.0, 5.0)), name="slope")]
    if obstacle:
        solids.append(Solid(Box((0.15, 0.2), (0.35, 0.3)), name="obstacle"))
    return Scene(
        name="slope", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 0.5))], walls=("x-", "x+", "y-"), solids=solids,
        effects={"gravity": {"g": (0.0, -G)}, "free_surface": {}}, rho0=1000.0,
        time=TimeSettings(t_end=1.0),
    )  # fmt: skip


def shaken(sim: Simulation, amplitude: float, seed: int = 3) -> Simulation:
    """The fluid displaced by up to +-amplitude dx per axis, kept dx/4 off every wall."""
    ps, scene = sim.particles, sim.scene
    f = ps.fluid
    ps.x[f] += np.random.default_rng(seed).uniform(-amplitude, amplitude, ps.x[f].shape) * scene.dx
    keep_inside(ps, scene.walls, scene.dx, 0.25 * scene.dx, scene.solids)
    return sim


DISK = Solid(Sphere((0.5, 0.45), 0.2), name="cylinder")
CASES = {
    "cylinder in a box": lambda: Simulation(boxed(DISK)),
    "cylinder in a box jitter 0.25": lambda: shaken(Simulation(boxed(DISK)), 0.25),
    "inclined floor": lambda: Simulation(sloped_tank()),
    "inclined floor jitter 0.25": lambda: shaken(Simulation(sloped_tank()), 0.25),
    "concave polygon jitter 0.25": lambda: shaken(
        Simulation(boxed(Solid(Polygon(NOTCH)), nx=12)), 0.25
    ),
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("theta", [0.0, 0.4])
def test_the_step_cannot_amplify_beside_any_solid(name, theta):
    sim = _quiet(CASES[name])
    assert (sim.particles.wall >= SOLID_BASE).sum() > 0
    sim.scene.projection.stabilisation = theta
    M, v = step_matrix(sim)
    w = np.sqrt(v)
    assert np.linalg.norm(w[:, None] * M / w[None, :], 2) <= 1 + 1e-12
    assert np.abs(np.linalg.eigvals(M)).max() <= 1 + 1e-12
    if theta == 0:
        assert np.abs(M @ M - M).max() < 1e-9


@pytest.mark.parametrize("name", ["cylinder in a box jitter 0.25", "concave polygon jitter 0.25"])
def test_gradient_of_a_constant_vanishes_beside_a_solid(name):
    sim = _quiet(CASES[name])
    _, ops, _ = operators(sim)
    proj = ops.projection
    assert proj.fluid.size == sim.particles.fluid.sum()
    g = proj.gradient(np.ones(proj.space.unknowns.size))
    assert np.abs(g).max() < 1e-9 / sim.scene.dx


def test_the_divergence_constraint_holds_beside_a_solid():
    """C u^{n+1} + c_B = 0 to the solver tolerance (theta = 0), the lid driving the flow
    round a cylinder."""
    scene = boxed(DISK)
    scene.projection.stabilisation = 0.0
    scene.solver.rtol = 1e-12
    sim = shaken(_quiet(lambda: Simulation(scene)), 0.2)
    sim.step()
    dt = sim.next_dt(1.0)
    state = copy.deepcopy(sim.step_state)
    _, ops, data = step_operators(sim.particles, scene, sim.physics, sim.t, dt, state)
    proj = ops.projection
    sim.step()
    defect = proj.divergence(sim.particles.v[proj.fluid], data)
    assert np.abs(defect).max() < 1e-8 * np.abs(data.c_b).max()


def test_a_tank_with_a_slope_and_an_obstacle_stays_at_rest():
    """100 sqrt(H/g) of a tank at rest over an inclined floor with a submerged box."""
    scene = sloped_tank(16, obstacle=True)
    H = 0.5
    scene.initial_pressure = lambda x: scene.rho0 * G * (H - x[:, 1])
    scene.time.t_end = 100 * math.sqrt(H / G)
    scene.time.force = 0.5  # dt = 0.5 sqrt(h / g): half the steps, a harder test if any
    scene.effects["viscosity"] = {"nu": 1e-3}
    sim = _quiet(lambda: Simulation(scene))
    fastest = 0.0
    while sim.t < scene.time.t_end:
        sim.step()
        fastest = max(fastest, float(np.abs(sim.particles.v[sim.particles.fluid]).max()))
    assert fastest < 1e-3 * math.sqrt(G * H)


def test_the_wall_particles_are_the_solids_band_of_the_lattice():
    scene = boxed(DISK)
    with pytest.warns(UserWarning, match=r"lattice points inside or within 0.25 dx of cylinder"):
        sim = Simulation(scene)
    ps = sim.particles
    on = ps.wall == SOLID_BASE
    grid = lattice((0.0, 0.0), (1.0, 1.0), scene.dx)
    phi = DISK.shape.signed_distance(grid)
    band = grid[(phi < 0) & (phi >= -scene.wall_layers * scene.dx)]
    assert np.allclose(np.sort(ps.x[on], axis=0), np.sort(band, axis=0))
    assert np.all(DISK.shape.signed_distance(ps.x[ps.fluid]) >= 0.25 * scene.dx)
    # the normals point from the fluid into the solid; mirrors are point reflections
    assert np.allclose(ps.normal[on], -DISK.shape.normal(ps.x[on]))
    m = mirror_offsets(ps, scene.walls, scene.dx, scene.solids)[on]
    assert np.allclose(DISK.shape.signed_distance(ps.x[on] + m),
                       -DISK.shape.signed_distance(ps.x[on]))  # fmt: skip
    # a box solid's mirrors are the box walls' (face and corner reflections)
    square = Solid(Box((0.3, 0.3), (0.7, 0.7)))
    ps2 = _quiet(lambda: Simulation(boxed(square))).particles
    inner = ps2.wall == SOLID_BASE
    x, mirror = ps2.x[inner], (ps2.x + mirror_offsets(ps2, (), 0.1, [square]))[inner]
    expected = x.copy()
    for a in range(2):
        below, above = x[:, a] < 0.3, x[:, a] > 0.7
        expected[below, a] = 0.6 - x[below, a]
        expected[above, a] = 1.4 - x[above, a]
    inside = ((x > 0.3) & (x < 0.7)).all(axis=1)
    nearest = np.argmin(np.stack([x[:, 0] - 0.3, 0.7 - x[:, 0], x[:, 1] - 0.3, 0.7 - x[:, 1]]),
                        axis=0)  # fmt: skip
    faces = np.array([0.3, 0.7, 0.3, 0.7])
    axis = nearest // 2
    rows = np.flatnonzero(inside)
    expected[rows, axis[rows]] = 2 * faces[nearest[rows]] - x[rows, axis[rows]]
    assert np.allclose(mirror, expected)


def test_fluid_in_a_solid_is_an_error_naming_it():
    sim = _quiet(lambda: Simulation(boxed(DISK)))
    ps = sim.particles
    k = int(np.flatnonzero(ps.fluid)[0])
    ps.x[k] = (0.5, 0.45)
    with pytest.raises(InputError, match=r"fluid particle \d+ inside the cylinder"):
        check_particles(ps, sim.scene)
    moved = keep_inside(ps, sim.scene.walls, sim.scene.dx, 0.25 * sim.scene.dx, sim.scene.solids)
    assert moved == 1
    assert DISK.shape.signed_distance(ps.x[k : k + 1])[0] == pytest.approx(0.25 * sim.scene.dx)


def test_solids_in_plain_data_and_bad_solids():
    scene = boxed(Solid(Polygon(NOTCH), name="notch")).check()
    again = Scene.from_dict(scene.to_dict())
    assert again.solids == scene.solids
    with pytest.raises(InputError, match=r"scene.solids\[0\].shape must be a 2D shape"):
        boxed(Solid(Sphere((0.5, 0.5, 0.5), 0.2))).check()
    with pytest.raises(InputError, match=r"scene.solids\[0\].slip must be one of no_slip"):
        boxed(Solid(Sphere((0.5, 0.5), 0.2), slip="sticky")).check()
    with pytest.raises(InputError, match=r"scene.solids\[0\]: unknown key 'colour'"):
        Scene.from_dict({**scene.to_dict(), "solids": [{"shape": NOTCH, "colour": 1}]})
    with pytest.raises(InputError, match=r"scene\.fluid lies entirely inside the solids"):
        _quiet(lambda: Simulation(boxed(Solid(Box((-1.0, -1.0), (2.0, 2.0))))))
