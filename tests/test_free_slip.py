"""Free-slip walls and solids: the ghost velocity is the fluid's field at the mirror point
reflected in the wall (tangential part kept, normal part mirrored about the wall's),
exact for quadratic fields; a body-forced channel between free-slip walls accelerates
as a plug (u = g t, no shear), where no-slip walls give a profile."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from isph.errors import InputError
from isph.flow.projection import ghost_field
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.flow.solids import SOLID_BASE, Solid
from isph.flow.walls import mirror_offsets, slip_reflections
from isph.particles import WALL
from isph.shapes import Sphere


def _quadratic(x: np.ndarray, curvature: float = 1.0) -> np.ndarray:
    """A velocity field with no symmetry about any wall: linear, plus `curvature` times
    a quadratic part."""
    X, Y = x[:, 0], x[:, 1]
    c = curvature
    u = 0.3 + 0.7 * X - 0.4 * Y + c * (0.5 * X * Y - 0.2 * Y**2)
    v = -0.1 + 0.2 * X + 0.9 * Y + c * (0.3 * X**2 - 0.6 * X * Y)
    return np.stack([u, v], axis=1)


def _linear(x: np.ndarray) -> np.ndarray:
    return _quadratic(x, 0.0)


def _box(free_slip, solids=(), nx=16):
    return Scene(
        name="slip", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("x-", "x+", "y-", "y+"),
        free_slip=free_slip, solids=list(solids), time=TimeSettings(t_end=1.0),
    ).check()  # fmt: skip


def _ghosts(scene, field):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the fluid trimmed around a solid
        sim = Simulation(scene)
    ps = sim.particles
    ps.v[ps.fluid] = field(ps.x[ps.fluid])
    ps.v[~ps.fluid] = 0.0
    u = ghost_field(ps, scene, sim.physics)
    return ps, u


def _reflected(ps, u, scene, field):
    """(ghosts, H u(x_m)) on the free-slip rows with fluid in reach, and H."""
    mirrors = mirror_offsets(ps, scene.walls, scene.dx, scene.solids)
    slip = slip_reflections(ps, scene.walls, scene.free_slip, scene.dx, scene.solids)
    seen = np.abs(u[slip.rows]).sum(1) > 0
    rows, H = slip.rows[seen], slip.reflect[seen]
    assert seen.mean() > 0.5  # most wall particles see fluid
    return u[rows], np.einsum("kab,kb->ka", H, field(ps.x[rows] + mirrors[rows])), rows, H


@pytest.mark.parametrize("free", [("y-",), ("x-", "y-"), ("x-", "x+", "y-", "y+")])
def test_a_free_slip_face_reflects_the_field_at_the_mirror_point(free):
    """u_b = H u(x_m): on a free-slip face the normal component flipped, at a corner of
    two free-slip faces both; a corner block beside a no-slip face keeps the no-slip
    ghost (the field continued to the wall's velocity at the face)."""
    scene = _box(free)
    ps, u = _ghosts(scene, _linear)
    got, expected, rows, H = _reflected(ps, u, scene, _linear)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)  # every fit is exact
    ps, u = _ghosts(scene, _quadratic)
    got, expected, _, _ = _reflected(ps, u, scene, _quadratic)
    exact = np.abs(got - expected).max(axis=1) < 1e-9
    assert exact.mean() > 0.8  # the quadratic fits; corner blocks' fall back to linear
    mirrors = mirror_offsets(ps, scene.walls, scene.dx)
    beyond_x = np.abs(mirrors[rows, 0]) > 0
    beyond_y = np.abs(mirrors[rows, 1]) > 0
    np.testing.assert_array_equal(H[:, 0, 0] < 0, beyond_x)
    np.testing.assert_array_equal(H[:, 1, 1] < 0, beyond_y)
    # no wall particle beyond a no-slip face is reflected
    slip = slip_reflections(ps, scene.walls, scene.free_slip, scene.dx)
    wall = ps.kind == WALL
    for side in set(scene.walls) - set(free):
        a, sgn = (0 if side[0] == "x" else 1), (1 if side[1] == "+" else -1)
        beyond = wall & (sgn * (ps.x[:, a] - (0.5 + sgn * 0.5)) > 0)
        assert not np.isin(np.flatnonzero(beyond), slip.rows).any()


def test_a_free_slip_solid_reflects_in_its_surface_normal():
    disk = Sphere((0.5, 0.5), 0.2)
    scene = _box((), [Solid(disk, slip="free_slip", name="disk")], nx=20)
    ps, u = _ghosts(scene, _linear)
    got, expected, rows, H = _reflected(ps, u, scene, _linear)
    assert (ps.wall[rows] == SOLID_BASE).all()  # the box walls stay no-slip
    n = disk.query(ps.x[rows]).normal
    np.testing.assert_allclose(np.einsum("kab,kb->ka", H, n), -n, atol=1e-12)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def _channel(free: bool, nx: int = 10) -> Scene:
    """Body-forced flow between walls y = 0 and 1, periodic in x, from rest."""
    return Scene(
        name="channel", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("y-", "y+"),
        free_slip=("y-", "y+") if free else (),
        effects={"viscosity": {"nu": 0.1}, "gravity": {"g": (1.0, 0.0)},
                 "periodic": {"axes": ["x"]}},
        time=TimeSettings(t_end=1.0),
    ).check()  # fmt: skip


def test_a_channel_between_free_slip_walls_accelerates_as_a_plug():
    """No shear at either wall: every particle's u = g t, v = 0 (the viscous term of a
    uniform field continued by the reflection is zero to 1e-14), where no-slip walls hold
    the fluid back beside them (the start of the Poiseuille profile).  Measured after 20
    steps: u within 3.9e-4 of g t, |v| < 3.4e-4 g t; the same scene without viscosity,
    no-slip or free-slip alike, is 1.8e-4 off beside the walls: the fluid sliding past
    the wall particles' lattice, not the slip model.  (The free-slip particles' ghost
    velocities as the projection's tangential wall data took |v| to 8e-6 g t here, but
    made the inviscid standing wave grow to 4x its amplitude in 10 periods at nx 40,
    against 1.7x: not kept.)"""
    out = {}
    for free in (True, False):
        sim = Simulation(_channel(free))
        for _ in range(20):
            sim.step()
        v = sim.particles.v[sim.particles.fluid]
        out[free] = (v, sim.t)
    v, t = out[True]
    np.testing.assert_allclose(v[:, 0], t, rtol=1e-3)
    assert np.abs(v[:, 1]).max() < 1e-3 * t
    v0, t0 = out[False]
    assert v0[:, 0].min() < 0.8 * t0  # the no-slip walls slow the fluid beside them


def test_free_slip_names_are_checked():
    with pytest.raises(InputError, match=r"scene\.free_slip"):
        Scene(name="bad", dim=2, dx=0.1, domain=((0, 0), (1, 1)), walls=("y-",),
              fluid=[FluidBlock((0, 0), (1, 1))], free_slip=("y+",)).check()  # fmt: skip
    with pytest.raises(InputError, match="no_slip, free_slip"):
        Solid(Sphere((0.5, 0.5), 0.1), slip="sticky").check(0, 2)
    scene = _box(("y-",))
    assert Scene.from_dict(scene.to_dict()).free_slip == ("y-",)
