"""The standing wave's theory and measurements against independent computations.

The viscous decay rate's closed form against quadrature of the dissipation
integrals; the start's displacement divergence-free and fitting the walls; the
wave fit on a synthetic damped cosine; the amplitude read from a displaced
lattice; and a short run of the wave against linear theory.
"""

from __future__ import annotations

import numpy as np
import pytest

from isph.apps.scenes import standing_wave as sw
from isph.flow.simulation import Simulation
from isph.geometry import lattice


def test_the_viscous_decay_rate_is_the_dissipation_integrals_over_twice_the_energy():
    """gamma = D / (2 E_w), D by quadrature: the interior 2 mu int e_ij e_ij of the
    potential flow and rho U^2 sqrt(nu omega / 2) / 2 per unit area of every no-slip
    wall (U the wall-tangential velocity's amplitude), each averaged over a period."""
    nu = 3.13e-3
    L, H, k, w = 2 * sw.H, sw.H, sw.K, sw.OMEGA
    A = sw.AMPLITUDE * w / (k * np.sinh(k * H))  # phi = A cos kx cosh ky sin wt
    x = (np.arange(800) + 0.5) * L / 800
    y = (np.arange(400) + 0.5) * H / 400
    X, Y = np.meshgrid(x, y, indexing="ij")
    pxx = -A * k**2 * np.cos(k * X) * np.cosh(k * Y)
    pxy = -A * k**2 * np.sin(k * X) * np.sinh(k * Y)
    strain2 = 2 * pxx**2 + 2 * pxy**2  # e_xx^2 + e_yy^2 + 2 e_xy^2, e_yy = -e_xx
    mu, s = sw.RHO * nu, np.sqrt(nu * w / 2)
    interior = 2 * mu * strain2.sum() * (L / 800) * (H / 400) / 2  # / 2: the mean of sin^2
    # a Stokes layer's rho U^2 sqrt(nu omega / 2) / 2 is already its mean over a period
    floor = 0.5 * sw.RHO * s * np.sum((A * k * np.sin(k * x)) ** 2) * (L / 800)
    walls = 2 * 0.5 * sw.RHO * s * np.sum((A * k * np.sinh(k * y)) ** 2) * (H / 400)
    gamma = (interior + floor + walls) / (2 * sw.wave_energy())
    assert sw.viscous_decay(nu, walls="no_slip") == pytest.approx(gamma, rel=1e-4)
    # the scene's free-slip walls: no shear stress of the potential flow on them, so
    # only the interior dissipates
    assert np.abs(pxy[0]).max() < 1e-2 * np.abs(pxy).max()  # x -> 0 (first column)
    assert sw.viscous_decay(nu) == pytest.approx(interior / (2 * sw.wave_energy()), rel=1e-4)
    assert interior / (2 * sw.wave_energy()) == pytest.approx(2 * nu * k**2, rel=1e-4)


def test_the_start_is_the_linear_waves_volume_keeping_displacement():
    x = lattice((0.0, 0.0), (2 * sw.H, sw.H), sw.H / 40)
    xi = sw.displaced(x) - x
    e = 1e-6
    div = (
        sum(
            (sw.displaced(x + e * np.eye(2)[a]) - sw.displaced(x - e * np.eye(2)[a]))[:, a]
            / (2 * e)
            for a in range(2)
        )
        - 2.0
    )
    assert np.abs(div).max() < 1e-8  # divergence-free: the particles keep their volume
    edge = np.array([[0.0, 0.5], [2 * sw.H, 0.3], [0.7, 0.0]])
    moved = sw.displaced(edge) - edge
    assert np.abs(moved[:2, 0]).max() < 1e-15 and abs(moved[2, 1]) < 1e-15  # walls, floor
    top = np.column_stack([x[:80, 0] * 0 + np.linspace(0, 2, 80), np.full(80, sw.H)])
    np.testing.assert_allclose((sw.displaced(top) - top)[:, 1],
                               sw.AMPLITUDE * np.cos(sw.K * top[:, 0]), atol=1e-15)  # fmt: skip
    assert np.abs(xi).max() <= sw.AMPLITUDE * np.cosh(sw.K * sw.H) / np.sinh(sw.K * sw.H)


def test_the_wave_fit_reads_period_and_decay_of_a_damped_cosine():
    t = np.linspace(0.0, 10.0, 4001)
    a = 0.3 * np.exp(-0.07 * t) * np.cos(2 * np.pi * t / 1.3 + 0.2)
    period, gamma = sw.fit_wave(t, a)
    assert period == pytest.approx(1.3, rel=1e-4)
    assert gamma == pytest.approx(0.07, rel=2e-2)


def test_the_amplitude_is_read_from_the_gauges_on_the_displaced_lattice():
    """The start's surface is a cos(kx) exactly (the displacement at y = H); the gauges
    read it within the lattice's error, converging with nx (0.983, 0.994 at nx 20, 40)."""
    readings = []
    for nx in (20, 40):
        dx = sw.H / nx
        x = sw.displaced(lattice((0.0, 0.0), (2 * sw.H, sw.H), dx))
        readings.append(sw.surface_mode(x, dx) / sw.AMPLITUDE)
    assert abs(readings[1] - 1.0) < 0.01
    assert abs(readings[1] - 1.0) < 0.5 * abs(readings[0] - 1.0)


def test_the_drift_is_split_from_the_oscillation():
    """A damped cosine 5 % faster than theory on a linear drift, sampled unevenly: the
    fit recovers period and decay, the split the drift."""
    t = np.sort(np.random.default_rng(1).uniform(0.0, 10 * sw.PERIOD, 900))
    drift = 0.04 * t
    a = drift + np.exp(-0.02 * t) * np.cos(1.05 * sw.OMEGA * t)
    period, _ = sw.fit_wave(*sw.split_drift(t, a, sw.PERIOD)[:2])
    tt, osc, slow = sw.split_drift(t, a, period)
    period, gamma = sw.fit_wave(tt, osc)
    assert period == pytest.approx(sw.PERIOD / 1.05, rel=1e-3)
    assert gamma == pytest.approx(0.02, rel=0.02)
    inner = (tt > sw.PERIOD) & (tt < tt[-1] - sw.PERIOD)
    assert np.abs(slow - 0.04 * tt)[inner].max() < 0.01


def test_a_short_standing_wave_oscillates_at_the_linear_period():
    """nx 20 for 1.5 periods (84 steps): the period 6.0 % longer than linear theory's
    (nx 10: 11.5 %; nx 40 over 3 periods: 4.5 %; the issue's 1 % is not reached:
    ``docs/simulator.md``), the amplitude kept within 6 %, and the fluid's energy
    never above its start by more than 1e-3 of it (the wave holds 5e-5 of it)."""
    sim = Simulation(sw.make_scene(20, 1.5))
    log = sw.WaveLog()
    sim.observers.append(log)
    sim.run()
    v = sw.validate(sim, log)
    assert 0.0 < v["period_error"] < 0.07
    assert abs(v["amplitude_end"] - 1.0) < 0.06
    e0 = sim.records[0].energy["start"]
    assert max(log.energy) < 1e-3 * e0


def test_the_free_surface_carries_the_viscous_normal_stress(monkeypatch):
    """The stress-free surface asks p = 2 mu e_nn there (Viscosity.surface_stress).  Its
    work on a standing wave is -2 mu <w dw/dy> over the surface, which with
    phi = A cos kx cosh ky gives the amplitude decay nu k^2 at any depth: half of
    Lamb's 2 nu k^2 (the other half is the tangential stress's, through the surface's
    vortical layer, which the model does not resolve).  nx 20, free-slip walls, 3
    periods at sqrt(g H) H / nu = 1000: the decay with the stress less the decay without
    it is 0.0225 - 0.0029 = 0.64 nu k^2 (nx 40 over 5 periods: 0.0315 - 0.0098 = 0.70
    nu k^2; nu k^2 = 0.0309 / s): the normal stress from a one-sided linear fit of the
    surface particles' velocity gradient falls short of it, converging slowly."""
    import isph.flow.physics.viscosity as viscosity

    nu = 3.13e-3
    rates = {}
    for stress in (True, False):
        if not stress:
            monkeypatch.setattr(viscosity.Viscosity, "HOOKS", ("acceleration", "dt_limit"))
        sim = Simulation(sw.make_scene(20, 3.0, nu))
        log = sw.WaveLog()
        sim.observers.append(log)
        sim.run()
        rates[stress] = sw.validate(sim, log)["decay_rate"]
    target = nu * sw.K**2
    assert 0.5 * target < rates[True] - rates[False] < 1.1 * target
    assert rates[False] < 0.5 * target
