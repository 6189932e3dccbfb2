"""The energy books of a step (:mod:`isph.flow.energy`) against what they must be.

The entries of every step add up to its change of the fluid's energy K + P (round-
off); a fluid at rest books no work; the viscous work of a Taylor-Green vortex is its
analytic dissipation 2 b K dt, b = -8 pi^2 / Re; the run's balance carries over from
step to step and survives the records' columns.
"""

from __future__ import annotations

import numpy as np
import pytest

from isph.apps.figures import plot_energy, run_figures
from isph.apps.scenes import dam_break, hydrostatic, taylor_green
from isph.flow.energy import balance, entries, kinetic, potential
from isph.flow.records import record_columns, records_from_columns
from isph.flow.run_output import RunOutput
from isph.flow.simulation import Simulation


def _run(scene, steps: int) -> Simulation:
    sim = Simulation(scene)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.fixture(scope="module")
def dam() -> Simulation:
    """The collapse at nx 12 to its first wall clamp (step 41: a particle put back
    inside the wall gap loses its velocity into the wall)."""
    return _run(dam_break.make_scene(12, 1e9), 45)


def test_every_steps_entries_add_up_to_its_change_of_energy(dam):
    for rec in dam.records:
        e = rec.energy
        assert {"work.gravity", "pressure", "carry", "potential.moves"} <= set(e)
        booked = sum(entries(e).values())
        assert e["end"] - e["start"] == pytest.approx(booked, abs=1e-11 * abs(e["start"]))
        assert abs(e["residual"]) <= 1e-11 * abs(e["start"])
    clamps = [r.energy["constraints"] for r in dam.records]
    assert min(clamps) < -1e-6 * abs(dam.records[0].energy["start"])  # booked, not lost
    for a, b in zip(dam.records, dam.records[1:], strict=False):
        assert b.energy["start"] == pytest.approx(a.energy["end"], rel=1e-13)
    ps, g = dam.particles, dam.physics.body_force(2)
    f = ps.fluid
    end = kinetic(ps.m[f], ps.v[f]) + potential(ps.m[f], ps.x[f], g)
    assert dam.records[-1].energy["end"] == pytest.approx(end, rel=1e-13)


def test_the_runs_balance_sums_the_steps(dam):
    total = dam.summary()["energy"]
    first, last = dam.records[0].energy, dam.records[-1].energy
    assert total["start"] == first["start"] and total["end"] == last["end"]
    gravity = sum(r.energy["work.gravity"] for r in dam.records)
    assert total["entries"]["work.gravity"] == pytest.approx(gravity, rel=1e-12)
    moves = sum(r.energy["potential.moves"] for r in dam.records)
    assert total["gravity_integration"] == pytest.approx(gravity + moves, rel=1e-9)
    assert abs(total["residual"]) <= 1e-10 * abs(total["start"])
    assert gravity > 0 and moves < 0  # the column falls: K gained from P


def test_the_books_survive_the_records_columns(dam):
    back = records_from_columns(record_columns(dam.records))
    assert [r.energy for r in back] == [r.energy for r in dam.records]


def test_a_fluid_at_rest_books_no_work():
    sim = _run(hydrostatic.make_scene(10), 10)
    for rec in sim.records:
        scale = abs(rec.energy["start"])
        for k, v in entries(rec.energy).items():
            assert abs(v) <= 1e-12 * scale, k


def test_the_viscous_work_of_a_taylor_green_vortex_is_its_analytic_dissipation():
    """dK/dt = 2 b K for the decaying mode: the books' viscous work over 20 steps
    against 2 b K dt with the step's own K (the Morris Laplacian is 3.4 % short at
    nx 20-40, its lattice moment: tests/test_physics.py)."""
    re = 100.0
    sim = _run(taylor_green.make_scene(30, re, 1e9), 20)
    b = -8.0 * np.pi**2 / re
    work = sum(r.energy["work.viscosity"] for r in sim.records)
    analytic = sum(b * (r.energy["start"] + r.energy["end"]) * r.dt for r in sim.records)
    assert work == pytest.approx(analytic, rel=0.05)
    assert work < 0
    assert all(r.energy["potential.moves"] == 0.0 for r in sim.records)  # no body force


def test_balance_of_no_steps_is_none():
    assert balance([]) is None
    assert Simulation(hydrostatic.make_scene(6)).summary()["energy"] is None


def test_the_energy_figure_draws_the_running_books(dam, tmp_path):
    e0 = abs(dam.records[0].energy["start"])
    fig = plot_energy(tmp_path / "energy.png", dam.records, scale=e0)
    assert (tmp_path / "energy.png").stat().st_size > 0
    lines = {ln.get_label(): ln for ln in fig.axes[0].lines}
    assert {"E - E0", "work.gravity", "potential.moves", "pressure"} <= set(lines)
    total = dam.summary()["energy"]
    change = lines["E - E0"].get_ydata()
    assert change[0] == 0.0 and change[-1] == pytest.approx(total["change"] / e0, rel=1e-12)
    gravity = lines["work.gravity"].get_ydata()[-1]
    assert gravity == pytest.approx(total["entries"]["work.gravity"] / e0, rel=1e-12)
    t = lines["E - E0"].get_xdata()
    assert t[0] == pytest.approx(dam.records[0].t - dam.records[0].dt) and t[-1] == dam.t


def test_isph_figures_draws_the_books_of_a_runs_checkpoint(tmp_path):
    """A run folder's frames and checkpoint: ``run_figures`` writes energy.png from
    the checkpoint's records (the same books the run kept)."""
    scene = dam_break.make_scene(8, 1e9)
    sim = Simulation(scene)
    out = RunOutput(tmp_path, every=1.0, checkpoint_every=1.0).attach(sim)
    for _ in range(4):
        sim.step()
    out.write_frame(sim)
    out.write_checkpoint(sim)
    paths = run_figures(tmp_path, strip=0)
    assert tmp_path / "energy.png" in paths and (tmp_path / "energy.png").stat().st_size > 0


def test_the_dam_breaks_collapse_creates_no_energy():
    """The collapse to T = 2.3 (the surge short of the far wall: nothing but the
    nu = 1e-6 viscosity takes energy out, nothing puts it in) at nx 12: E never rises
    above E0 by more than 0.1 % (with the band beneath the surface shifted outwards
    it rose 6.6 %), and what it loses stays a loss of the scheme, not of the flow
    (under 5 %: -2.1 % measured)."""
    sim = Simulation(dam_break.make_scene(12, 2.3))
    sim.run()
    e0 = sim.records[0].energy["start"]
    change = np.array([r.energy["end"] for r in sim.records]) - e0
    assert change.max() <= 1e-3 * abs(e0)
    assert change[-1] > -0.05 * abs(e0)


def test_a_residual_above_the_scenes_bound_is_reported_and_warned(dam):
    """The books of the collapse leave round-off (under the default 1e-9 of max |E|);
    a scene that asks for less than round-off gets the excess in the summary and a
    warning, never silence."""
    summary = dam.summary()["energy"]
    assert summary["residual_exceeded"] is False
    assert 0.0 <= summary["residual_relative"] < 1e-12
    bound = dam.scene.output.energy_residual
    try:
        dam.scene.output.energy_residual = 1e-300
        with pytest.warns(RuntimeWarning, match="energy_residual"):
            tight = dam.energy_balance()
    finally:
        dam.scene.output.energy_residual = bound
    assert tight["residual_exceeded"] is True and tight["residual_bound"] == 1e-300
