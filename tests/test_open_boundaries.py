"""Open boundaries (isph.flow.physics.open_boundaries): a channel fed by a parabolic
inflow and drained through an outflow (each kind) keeps Poiseuille's profile and pressure
gradient, its mass and energy books balance to round-off, particles are exchanged as
documented, and the step with buffers cannot amplify."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_projection import step_matrix

from isph.errors import InputError, SolverBreakdownError
from isph.flow.invariants import InvariantCheck
from isph.flow.physics.open_boundaries import INFLOW, OUTFLOW, RESERVE
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.particles import FLUID, WALL

H, LENGTH, U = 1.0, 2.0, 1.0


def profile(y: np.ndarray) -> np.ndarray:
    """Poiseuille's u(y) = 4 U y (H - y) / H^2 (maximum U on the axis)."""
    return 4.0 * U * y * (H - y) / H**2


def inflow(x: np.ndarray, t: float) -> np.ndarray:
    out = np.zeros_like(x)
    out[:, 0] = profile(x[:, 1])
    return out


def channel(nx: int = 10, nu: float = 1.0, t_end: float = 1.0, **open_kw) -> Scene:
    """A channel 2H long between no-slip walls, the parabolic profile flowing in at
    x = 0 and out at x = 2H, started from it."""
    effects = {"viscosity": {"nu": nu}, "shifting": {},
               "open_boundaries": {"inflow": {"side": "x-", "velocity": inflow},
                                   "outflow": {"side": "x+"}, **open_kw}}  # fmt: skip
    return Scene(
        name="channel", dim=2, dx=H / nx, domain=((0.0, 0.0), (LENGTH, H)),
        fluid=[FluidBlock((0.0, 0.0), (LENGTH, H))], walls=("y-", "y+"), effects=effects,
        initial_velocity=lambda x: inflow(x, 0.0), time=TimeSettings(t_end=t_end),
    )  # fmt: skip


def _steady(kind: str) -> Simulation:
    """The nx 10 channel at nu = 1 (Re 1) after 1.5 s, 1.5 viscous times H^2 / nu,
    with the invariant check on every step."""
    sim = Simulation(channel(t_end=1.5, outflow={"side": "x+", "kind": kind}))
    sim.observers.append(InvariantCheck(sim))
    sim.run()
    return sim


@pytest.fixture(scope="module")
def steady() -> Simulation:
    return _steady("pressure")


@pytest.mark.parametrize("kind", ["pressure", "zero_gradient", "convective"])
def test_the_channel_keeps_poiseuille_flow_and_its_pressure_gradient(kind, steady):
    """dp/dx = mu u'' = -8 mu U / H^2 drives the profile the inflow brings.  Measured at
    nx 10, t = 1.5 (the middle half of the channel): u within 1.3 % of U, the pressure
    gradient 3-4 % low (-7.74 with the zero-gradient outflow; nx 20 at t = 1: -7.79),
    each outflow."""
    sim = steady if kind == "pressure" else _steady(kind)
    ps, scene = sim.particles, sim.scene
    f = ps.fluid
    x, v, p = ps.x[f], ps.v[f], ps.p[f]
    mid = (x[:, 0] > 0.5) & (x[:, 0] < 1.5)
    assert np.abs(v[mid, 0] - profile(x[mid, 1])).max() < 0.03 * U
    assert np.abs(v[mid, 1]).max() < 0.01 * U
    slope = np.polyfit(x[mid, 0], p[mid], 1)[0]
    out = (ps.kind == WALL) & (ps.wall == OUTFLOW)
    if kind == "pressure":  # the outflow's Dirichlet p = 0; an extrapolated one elsewhere
        assert out.sum() > 0 and not ps.p[out].any()
    else:
        assert np.abs(ps.p[out]).max() > 0
    nu = sim.physics.viscosity
    assert slope == pytest.approx(-8.0 * scene.rho0 * nu * U / H**2, rel=0.05)


def test_mass_and_energy_books_balance_to_round_off(steady):
    """Every step: the fluid mass after it is the mass before plus what entered less
    what left; the flux in over the run is the inflow's, rho U (2/3) H t; the energy
    books, with what the exchange carried in and out, leave round-off."""
    recs = steady.records
    mass = np.array([r.mass for r in recs])
    change = np.array([r.mass_in - r.mass_out for r in recs])
    start = recs[0].mass - change[0]
    np.testing.assert_allclose(mass, start + np.cumsum(change), rtol=0, atol=1e-12 * start)
    flux_in = sum(r.mass_in for r in recs)
    expected = steady.scene.rho0 * U * 2.0 / 3.0 * H * steady.t
    assert flux_in == pytest.approx(expected, rel=0.05)
    assert sum(r.mass_out for r in recs) == pytest.approx(flux_in, rel=0.05)
    books = steady.energy_balance()
    assert books["entries"]["open.in"] > 0 > books["entries"]["open.out"]
    assert abs(books["residual"]) < 1e-12 * abs(books["start"])


def test_the_exchange_moves_particles_between_buffer_fluid_and_reserve():
    """A buffer particle past the inflow face becomes fluid and a new one appears one
    buffer length behind it (a new id); fluid past the outflow face joins the outflow
    buffer; an outflow particle past the buffer's end is parked in the reserve."""
    sim = Simulation(channel())
    ps, term = sim.particles, sim.physics.get("open_boundaries")
    length = term.length
    inflow_rows = np.flatnonzero((ps.kind == WALL) & (ps.wall == INFLOW))
    assert ps.x[inflow_rows, 0].min() > -length and ps.x[inflow_rows, 0].max() < 0
    b = inflow_rows[np.argmax(ps.x[inflow_rows, 0])]
    f = np.flatnonzero(ps.fluid)[np.argmax(ps.x[ps.fluid, 0])]
    parked_before = ((ps.kind == WALL) & (ps.wall == RESERVE)).sum()
    ps.x[b, 0] = 0.01
    ps.x[f, 0] = LENGTH + 0.01
    y_b, old_ids = ps.x[b, 1], ps.extra["id"].copy()
    ex = term.exchange(ps, 0.0)
    assert ex.entered.tolist() == [b] and ex.left.tolist() == [f]
    assert ps.kind[b] == FLUID and ps.kind[f] == WALL and ps.wall[f] == OUTFLOW
    new = np.flatnonzero(ps.extra["id"] != old_ids)
    assert new.size == 1 and ps.wall[new[0]] == INFLOW
    np.testing.assert_allclose(ps.x[new[0]], [0.01 - length, y_b])
    assert ps.extra["id"][new[0]] == old_ids.max() + 1
    np.testing.assert_allclose(ps.v[new[0]], inflow(ps.x[new], 0.0)[0])
    ps.x[f, 0] = LENGTH + length + 0.01
    term.exchange(ps, 0.0)
    assert ps.wall[f] == RESERVE and (ps.wall == RESERVE).sum() == parked_before
    assert np.abs(ps.x[f, 0] - LENGTH).min() > 2 * length  # parked out of every support


@pytest.mark.parametrize("theta", [0.0, 0.4])
@pytest.mark.parametrize("kind", ["pressure", "zero_gradient"])
def test_the_step_with_open_boundaries_cannot_amplify(theta, kind):
    """M = I - V^-1 C^T K^-1 C of a jittered channel with both buffers: V-norm and
    spectral radius <= 1 (the buffers are boundary data, as walls are; a pressure
    outflow's a Dirichlet one)."""
    scene = channel(outflow={"side": "x+", "kind": kind})
    scene.projection.stabilisation = theta
    sim = Simulation(scene)
    ps = sim.particles
    f = ps.fluid
    rng = np.random.default_rng(2)
    ps.x[f] += rng.uniform(-0.2, 0.2, ps.x[f].shape) * scene.dx
    ps.x[f, 1] = np.clip(ps.x[f, 1], 0.25 * scene.dx, H - 0.25 * scene.dx)
    last = np.flatnonzero(f)[ps.x[f, 0] > LENGTH - scene.dx]  # the last column: outflow rows
    ps.kind[last], ps.wall[last] = WALL, OUTFLOW
    assert ((ps.wall == INFLOW) & (ps.kind == WALL)).sum() > 0
    M, v = step_matrix(sim)
    w = np.sqrt(v)
    assert np.linalg.norm(w[:, None] * M / w[None, :], 2) <= 1 + 1e-12
    assert np.abs(np.linalg.eigvals(M)).max() <= 1 + 1e-12


def test_bad_open_boundaries_are_refused_naming_the_setting():
    with pytest.raises(InputError, match=r"open_boundaries.*inflow"):
        Simulation(dataclasses.replace(channel(), walls=("x-", "y-", "y+")))
    bad = channel()
    bad.effects["open_boundaries"]["outflow"] = {"side": "x-"}
    with pytest.raises(InputError, match="two faces"):
        Simulation(bad)
    nan = channel()
    nan.effects["open_boundaries"]["inflow"]["velocity"] = lambda x, t: np.full_like(x, np.nan)
    with pytest.raises(InputError, match="inflow velocity must return finite"):
        Simulation(nan).step()
    periodic = channel()
    periodic.effects["periodic"] = {"axes": ["x"]}
    with pytest.raises(InputError, match="periodic"):
        Simulation(periodic)
    with pytest.raises(InputError, match="less than the kernel's support"):
        Simulation(channel(layers=1))


def test_an_exhausted_reserve_stops_the_run_with_the_remedy():
    sim = Simulation(channel(reserve=0.01))
    ps, term = sim.particles, sim.physics.get("open_boundaries")
    inflow_rows = np.flatnonzero((ps.kind == WALL) & (ps.wall == INFLOW))
    ps.x[inflow_rows, 0] += term.length  # the whole buffer enters at once
    with pytest.raises(SolverBreakdownError, match=r"reserve ran out.*larger 'reserve'"):
        term.exchange(ps, 0.0)
