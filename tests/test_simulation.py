"""Short, low-resolution validations of the simulator against analytic and published data.

Full-resolution validations are the case scripts (numbers in the closing notes).
"""

from __future__ import annotations

import numpy as np
import pytest

from isph.apps.scenes import cavity, dam_break, hydrostatic, poiseuille, taylor_green
from isph.errors import SolverBreakdownError
from isph.flow.projection import STAGES
from isph.flow.simulation import Simulation
from isph.particles import FLUID


def test_hydrostatic_pressure_and_rest() -> None:
    # long enough (t = 8, ~30 sloshing periods of a cell) for a slowly growing
    # mode at the waterline to show: one grew from 1e-6 to 4e-3 sqrt(gH) by t = 8
    sim = Simulation(hydrostatic.make_scene(16, 8.0))
    speed = hydrostatic.MaxSpeed()
    sim.observers.append(speed)
    sim.run()
    err = hydrostatic.validate(sim, speed)
    assert err["max_pressure_error_over_rho_g_H"] < 0.01
    assert err["max_speed_over_sqrt_gH"] < 1e-4


def test_hydrostatic_3d() -> None:
    # at rest to round-off (4e-15, 3e-15) since the surface level is tangent to both
    # walls of a vertical edge; the level tilted there had driven 5e-4 sqrt(gH)
    sim = Simulation(hydrostatic.make_scene(5, 0.3, dim=3))
    speed = hydrostatic.MaxSpeed()
    sim.observers.append(speed)
    sim.run()
    err = hydrostatic.validate(sim, speed)
    assert err["max_pressure_error_over_rho_g_H"] < 1e-10
    assert err["max_speed_over_sqrt_gH"] < 1e-10


def test_poiseuille_early_times_against_series() -> None:
    sim = Simulation(poiseuille.make_scene(10, 0.12))
    prof = poiseuille.Profiles()
    sim.observers.append(prof)
    sim.run(stops=list(poiseuille.SAMPLE_TIMES))
    err = poiseuille.validate(sim, prof)
    for key in (
        "max_error_over_umax_t0.0225",
        "max_error_over_umax_t0.045",
        "max_error_over_umax_t0.1125",
    ):
        assert err[key] < 0.01, (key, err[key])


@pytest.mark.slow
def test_taylor_green_at_nx_50() -> None:
    """The stable-projection issue's target: nx 50, Re 100, t = 2 (about 20 s)."""
    sim = Simulation(taylor_green.make_scene(50, 100.0, 2.0))
    log = taylor_green.EnergyLog(100.0)
    sim.observers.append(log)
    sim.run()
    err = taylor_green.validate(sim, log)
    assert err["decay_rate_error"] < 0.02  # measured 0.56 %
    assert err["l1_velocity"] < 0.01  # measured 0.0081


@pytest.mark.slow
def test_coarse_cavity_against_ghia() -> None:
    sim = Simulation(cavity.make_scene(16, 100.0, 4.0))
    window = cavity.CenterlineWindow(100.0, 3.0)
    sim.observers.append(window)
    sim.run(stops=window.times(4.0))
    err = cavity.validate(sim, window)
    assert err["samples"] == 5 and err["window"] == [3.0, 4.0]
    assert err["rms_u_vs_ghia"] < 0.03 and err["rms_v_vs_ghia"] < 0.03  # measured 0.019, 0.024


def test_conservation_and_finiteness() -> None:
    sim = Simulation(dam_break.make_scene(8, 0.5))
    ps = sim.particles
    n0, m0 = ps.n, ps.m[ps.kind == FLUID].sum()
    kinds0 = ps.kind.copy()
    for _ in range(6):
        sim.step()
    assert ps.n == n0 and np.array_equal(ps.kind, kinds0)
    assert ps.m[ps.kind == FLUID].sum() == m0  # exactly: masses never change
    assert np.isfinite(ps.x).all() and np.isfinite(ps.v).all() and np.isfinite(ps.p).all()
    # no fluid particle leaves the tank through a wall
    f = ps.kind == FLUID
    assert (ps.x[f, 0] > 0).all() and (ps.x[f, 0] < 4.0).all() and (ps.x[f, 1] > 0).all()


def test_records_hold_the_step_diagnostics() -> None:
    sim = Simulation(poiseuille.make_scene(10, 0.01))
    sim.run()
    h = sim.history()
    assert np.all(np.diff(h["t"]) > 0) and np.isclose(h["t"][-1], 0.01)
    assert np.all(h["iterations"] >= 0) and np.all(h["converged"])
    assert np.all(h["max_div"] >= 0) and np.all(h["kinetic_energy"] > 0)
    for r in sim.records:
        assert set(r.timings) == set(STAGES)
        assert all(v >= 0 for v in r.timings.values())


def test_blow_up_is_reported() -> None:
    sim = Simulation(poiseuille.make_scene(10, 1.0))
    sim.step()
    sim.particles.v[np.flatnonzero(sim.particles.kind == FLUID)[3]] = np.nan
    with pytest.raises(SolverBreakdownError, match=r"non-finite v before the step at t = "):
        sim.step()


def test_projection_step_does_not_amplify():
    """At dt -> 0 (viscosity and convection negligible) one step is the projection
    alone, which must not be expansive: every eigenvalue of its Jacobian (finite
    differences over the fluid velocities) has modulus <= 1."""
    import dataclasses

    scene = cavity.make_scene(10, 1000.0, 1e9)
    scene = dataclasses.replace(
        scene,
        time=dataclasses.replace(scene.time, dt_max=1e-9, dt_min=1e-15, scheme="euler"),
        solver=dataclasses.replace(scene.solver, rtol=1e-12),
    )
    sim = Simulation(scene)
    sim.step()
    f = np.flatnonzero(sim.particles.fluid)
    state = sim.state()

    def step_from(v):
        sim.restore(*state)
        sim.particles.v[f] = v.reshape(-1, 2)
        sim.step()
        return sim.particles.v[f].ravel().copy()

    v0 = sim.particles.v[f].ravel().copy()
    base, eps = step_from(v0), 1e-3
    J = np.empty((v0.size, v0.size))
    for k in range(v0.size):
        e = v0.copy()
        e[k] += eps
        J[:, k] = (step_from(e) - base) / eps
    assert np.abs(np.linalg.eigvals(J)).max() <= 1.0 + 1e-6


def test_an_output_time_rounded_just_before_the_end_leaves_no_sliver_step(tmp_path) -> None:
    """Output times are rounded to 12 digits: 8 T of the dam break lands 2.9e-12 s
    after the frame time 32 x 0.25 T, and the run took that step (dt = 2.9e-12, its
    pressure 9e12 Pa).  Now a stop that near the end is the end."""
    from isph.flow.driver import Driver
    from isph.flow.run_output import RunOutput
    from isph.flow.simulation import landing_times

    end = 8.0 * dam_break.T_SCALE
    frame = float(f"{32 * 0.25 * dam_break.T_SCALE:.12g}")
    assert 0 < end - frame < 1e-11  # the rounding that made the sliver
    assert landing_times(0.0, end, [frame, 0.5 * end]) == [0.5 * end, end]
    scene = dam_break.make_scene(6, 8.0)
    sim = Simulation(scene)
    sim.t = frame - 2e-3  # a few steps before the end
    Driver(sim, RunOutput(tmp_path, every=0.25 * dam_break.T_SCALE)).run()
    assert sim.t == end
    assert min(r.dt for r in sim.records) > 1e-6
