"""Solids with prescribed motion (isph.flow.physics.moving_solids): circular Couette
flow between a rotating disk and a fixed ring against its closed form (velocity and
torque), rigid placement without drift, a rotating paddle the fluid never enters and
the step on assembled matrices beside it, and the motions' bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from test_projection import step_matrix

from isph.errors import InputError
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.flow.solids import SOLID_BASE, Solid
from isph.flow.walls import inside_walls
from isph.shapes import Box, Sphere, Transformed, rotation_2d, shape_from_dict

R1, R2, OMEGA, NU = 0.25, 0.5, 1.0, 0.05


def couette(nx: int, t_end: float) -> Scene:
    """A disk of radius R1 turning at OMEGA inside a fixed ring of radius R2."""
    dx, pad = 1.0 / nx, 4.0 / nx
    return Scene(
        name="couette", dim=2, dx=dx, domain=((-R2 - pad,) * 2, (R2 + pad,) * 2),
        fluid=[Sphere((0.0, 0.0), R2) - Sphere((0.0, 0.0), R1)],
        solids=[Solid(Sphere((0.0, 0.0), R1), name="rotor"),
                Solid(Box((-1.0, -1.0), (1.0, 1.0)) - Sphere((0.0, 0.0), R2), name="stator")],
        effects={"viscosity": {"nu": NU}, "shifting": {},
                 "moving_solids": {"motions": {"rotor": {"angular_velocity": OMEGA}}}},
        time=TimeSettings(t_end=t_end),
    ).check()  # fmt: skip


def _quiet(make):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return make()


def test_circular_couette_flow_and_its_torque():
    """u_theta = A r + B / r, A = -OMEGA R1^2 / (R2^2 - R1^2), B = OMEGA R1^2 R2^2 /
    (R2^2 - R1^2); the torque per unit length 4 pi mu OMEGA R1^2 R2^2 / (R2^2 - R1^2) on
    each cylinder, opposite.  Measured at t = 1.5 (nx 20) / 1.0 (nx 40): u_theta within
    1.3 / 0.85 % of OMEGA R1, the rotor's torque -2.6 / -2.0 %, the stator's +1.5 /
    +1.3 %.  (With the wall particles' own velocity as their no-slip value the fluid
    slipped 5.7 % at the rotor; with d u / dn uncorrected for the rotation the rotor's
    torque was 40 % low.)"""
    sim = _quiet(lambda: Simulation(couette(20, 1.5)))
    ps = sim.particles
    rotor = ps.wall == SOLID_BASE
    ids = ps.extra["id"][rotor]
    start = {int(i): x for i, x in zip(ids, ps.x[rotor], strict=True)}
    while sim.t < 1.5 * (1 - 1e-12):
        rec = sim.step()
    ps = sim.particles
    f = ps.fluid
    x = ps.x[f]
    r = np.linalg.norm(x, axis=1)
    ut = (x[:, 0] * ps.v[f, 1] - x[:, 1] * ps.v[f, 0]) / r
    a = -OMEGA * R1**2 / (R2**2 - R1**2)
    b = OMEGA * R1**2 * R2**2 / (R2**2 - R1**2)
    assert np.abs(ut - (a * r + b / r)).max() < 0.02 * OMEGA * R1
    torque = 4 * math.pi * sim.scene.rho0 * NU * OMEGA * R1**2 * R2**2 / (R2**2 - R1**2)
    assert rec.forces["rotor.moment"] == pytest.approx(-torque, rel=0.04)
    assert rec.forces["stator.moment"] == pytest.approx(torque, rel=0.03)
    # the rotor turned rigidly by OMEGA t: each particle where the rotation puts it
    rotor = ps.wall == SOLID_BASE
    expected = np.array([start[int(i)] for i in ps.extra["id"][rotor]]) @ rotation_2d(1.5).T
    assert np.abs(ps.x[rotor] - expected).max() < 1e-12
    assert (
        inside_walls(ps, (), sim.scene.dx, sim.physics.place_solids(sim.scene.solids, sim.t)) == {}
    )


def paddle(nx: int = 12) -> Scene:
    """A flat paddle (0.5 x 0.1) turning at 2 rad/s in a closed box of fluid."""
    return Scene(
        name="paddle", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("x-", "x+", "y-", "y+"),
        solids=[Solid(Box((0.25, 0.45), (0.75, 0.55)), name="paddle")],
        effects={"viscosity": {"nu": 0.01},
                 "moving_solids": {"motions": {"paddle": {"angular_velocity": 2.0}}}},
        time=TimeSettings(t_end=1.0),
    )  # fmt: skip


def test_a_rotating_paddle_keeps_the_fluid_out_and_the_step_cannot_amplify():
    sim = _quiet(lambda: Simulation(paddle()))
    while sim.t < 0.4:
        sim.step()
        placed = sim.physics.place_solids(sim.scene.solids, sim.t)
        assert inside_walls(sim.particles, sim.scene.walls, sim.scene.dx, placed) == {}
        assert np.isfinite(sim.particles.v).all()
    on = sim.particles.wall == SOLID_BASE
    assert np.abs(placed[0].shape.signed_distance(sim.particles.x[on])).max() < 3 * sim.scene.dx
    # the step on assembled matrices with the paddle turned by 0.8 rad
    M, v = step_matrix(sim)
    w = np.sqrt(v)
    assert np.linalg.norm(w[:, None] * M / w[None, :], 2) <= 1 + 1e-12


def test_placed_shapes_and_bad_motions():
    base = Box((0.0, 0.0), (2.0, 1.0))
    moved = Transformed(base, rotation_2d(0.3), (0.5, -0.2))
    X = np.random.default_rng(2).uniform(-1, 3, (50, 2))
    x = X @ rotation_2d(0.3).T + (0.5, -0.2)
    assert np.allclose(moved.signed_distance(x), base.signed_distance(X))
    assert shape_from_dict(moved.to_dict()) == moved
    with pytest.raises(InputError, match="rotation must be a"):
        Transformed(base, [[1.0, 1.0], [0.0, 1.0]], (0.0, 0.0))
    scene = paddle()
    scene.effects["moving_solids"] = {
        "motions": {"paddle": {"displacement": lambda t: (1.0 + t, 0.0)}}
    }
    with pytest.raises(InputError, match="must start where the shape is given"):
        Simulation(scene)
    scene.effects["moving_solids"] = {"motions": {"wheel": {"angular_velocity": 1.0}}}
    with pytest.raises(InputError, match="moving_solids"):
        scene.check()
    # towed at 0.5 for t_end = 1: the paddle (x up to 0.75) would reach x = 1.25
    scene.effects["moving_solids"] = {"motions": {"paddle": {"velocity": (0.5, 0.0)}}}
    with pytest.raises(InputError, match=r"'paddle' leaves the domain at t = 0.5\d* along x"):
        Simulation(scene)
    scene.effects["moving_solids"] = {"motions": {"paddle": {"velocity": (0.2, 0.0)}}}
    assert _quiet(lambda: Simulation(scene)).physics.moving_solids() == {0}  # stays inside


def test_a_3d_motion_is_a_rigid_rotation_about_its_centre():
    """The rotation vector form (Rodrigues): carried points keep their distances, the
    velocity is omega x (x - c) + V, and a quarter turn about z maps x to y."""
    from isph.flow.physics.moving_solids import Motion

    w = np.array([0.0, 0.0, math.pi / 2])
    m = Motion({"angular_velocity": w, "velocity": (1.0, 0.0, 0.0)}, np.zeros(3), 3, "top")
    x = np.random.default_rng(4).normal(size=(20, 3))
    y = m.carry(x, 0.0, 1.0)
    d0 = np.linalg.norm(x[:, None] - x[None], axis=2)
    assert np.allclose(np.linalg.norm(y[:, None] - y[None], axis=2), d0)
    e = np.array([[1.0, 0.0, 0.0]])
    assert np.allclose(m.carry(e, 0.0, 1.0), [[1.0, 1.0, 0.0]])  # turned, then moved by V
    assert np.allclose(m.velocity(x, 0.0), np.cross(w, x) + np.array([1.0, 0.0, 0.0]), atol=1e-6)
    shape = m.placed(Sphere((0.0, 0.0, 0.0), 0.5), 1.0)
    assert np.allclose(shape.signed_distance([[1.0, 0.0, 0.0]]), [-0.5])


def test_a_run_with_a_moving_solid_resumes_where_the_solid_is():
    """Turned by 90 degrees, fluid lies where the paddle was at t = 0: the check of
    a resumed state must not hold it against the paddle's first place (it did), and the
    resumed run continues as the uninterrupted one."""
    sim = _quiet(lambda: Simulation(paddle()))
    while sim.t < 0.8:
        sim.step()
    ps = sim.particles
    f = np.flatnonzero(ps.fluid)
    k = f[np.argmin(np.linalg.norm(ps.x[f] - (0.3, 0.5), axis=1))]
    ps.x[k] = (0.3, 0.5)  # in the paddle's first place, outside the turned paddle
    assert sim.physics.place_solids(sim.scene.solids, sim.t)[0].shape.signed_distance(
        ps.x[k : k + 1])[0] > 0.1  # fmt: skip
    arrays, meta = sim.state()
    again = Simulation.from_state(sim.scene, arrays, meta)
    for s in (sim, again):
        s.step()
    assert again.t == sim.t
    assert np.array_equal(again.particles.x, sim.particles.x)
