"""Tests for isph.flow.driver: breakdowns leave the last good frame and checkpoint, unconverged
solves fall back inside the step (the scene's fallback chain) and, failing that, are
retried with the fallback solver, observers see accepted steps only."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from tiny_scenes import poiseuille, taylor_green

import isph.flow.projection
import isph.flow.simulation
from isph.errors import InputError, SolverBreakdownError
from isph.flow.driver import Driver
from isph.flow.run_output import RunOutput, resume
from isph.flow.simulation import Simulation
from isph.flow.summary import format_summary, run_summary
from isph.io import latest_checkpoint, load_checkpoint, read_frame, read_pvd


def states_of(sim):
    """Observer recording (steps, t, particle arrays) after every accepted step."""

    def copy(s):
        return (s.steps, s.t, {k: v.copy() for k, v in s.particles.arrays().items()})

    seen = [copy(sim)]
    sim.observers.append(lambda s, r: seen.append(copy(s)))
    return seen


def break_at(monkeypatch, step: int) -> None:
    """Make step number `step` blow up: the real step runs, then its state is wrecked and the
    error isph.flow.projection raises is raised.  Simulation calls ``advance`` by the name it
    imported, so both module attributes are patched."""
    real = isph.flow.projection.advance
    calls = {"n": 0}

    def advance(ps, scene, physics, t, dt, cache):
        calls["n"] += 1
        rec = real(ps, scene, physics, t, dt, cache)
        if calls["n"] == step:
            ps.v[0] = np.nan
            raise SolverBreakdownError(f"non-finite v after the step at t = {t:.6g}")
        return rec

    monkeypatch.setattr(isph.flow.projection, "advance", advance)
    monkeypatch.setattr(isph.flow.simulation, "advance", advance)


def test_breakdown_leaves_the_last_good_frame_and_checkpoint(tmp_path, monkeypatch):
    k = 6
    break_at(monkeypatch, k)
    sim = Simulation(taylor_green(t_end=0.2))
    seen = states_of(sim)
    driver = Driver(sim, RunOutput(tmp_path, every=0.05, checkpoint_every=0.1), progress=False)
    with pytest.raises(SolverBreakdownError) as info:
        driver.run()
    steps, t_good, good = seen[-1]
    assert steps == k - 1 and len(seen) == k  # observers never saw the failed step
    msg = str(info.value)
    assert f"step {k} " in msg and f"t = {t_good:.6g}" in msg and "non-finite v" in msg
    assert "resume from" in msg and driver.status == "breakdown"
    # the simulation is back at the last good state, untouched by the wrecked step
    assert sim.steps == k - 1 and sim.t == t_good and len(sim.records) == k - 1
    for name, v in good.items():
        np.testing.assert_array_equal(sim.particles.arrays()[name], v, err_msg=name)
    # the series: the regular frames before the failure, then the last good state
    entries = read_pvd(tmp_path / "particles.pvd")
    regular = [t for t in (0.0, 0.05, 0.1, 0.15) if t < t_good]
    assert [e.time for e in entries] == [*regular, t_good]
    x, data = read_frame(tmp_path / entries[-1].file, dim=2)
    np.testing.assert_array_equal(x, good["x"])
    np.testing.assert_array_equal(data["velocity"], good["v"])
    # its checkpoint restores it, and the run continues from there as if nothing happened
    arrays, meta = load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))
    assert meta["steps"] == k - 1 and meta["t"] == t_good
    np.testing.assert_array_equal(arrays["particles.v"], good["v"])
    monkeypatch.undo()
    resumed, out = resume(tmp_path, taylor_green(t_end=0.2))
    Driver(resumed, out, progress=False).run()
    straight = Simulation(taylor_green(t_end=0.2))
    Driver(straight, RunOutput(tmp_path / "straight", every=0.05, checkpoint_every=0.1),
           progress=False).run()  # fmt: skip
    assert resumed.t == straight.t == 0.2 and resumed.steps == straight.steps
    for name, v in straight.particles.arrays().items():
        np.testing.assert_array_equal(resumed.particles.arrays()[name], v, err_msg=name)


def test_breakdown_in_the_first_step_checkpoints_the_initial_state(tmp_path, monkeypatch):
    break_at(monkeypatch, 1)
    sim = Simulation(poiseuille())
    x0 = sim.particles.x.copy()
    with pytest.raises(SolverBreakdownError, match=r"step 1 \(from t = 0\)"):
        Driver(sim, RunOutput(tmp_path), progress=False).run()
    arrays, meta = load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))
    assert meta["steps"] == 0 and meta["t"] == 0.0
    np.testing.assert_array_equal(arrays["particles.x"], x0)


def test_a_collapsing_time_step_is_a_breakdown(tmp_path):
    """dt below dt_min (a flow that blew up) stops the run like any breakdown:
    a clear message naming the time, the last good state checkpointed."""
    scene = taylor_green(t_end=0.1)
    sim = Simulation(scene)
    for _ in range(3):
        sim.step()
    t_good = sim.t
    sim.scene.time.dt_min = 10.0  # every dt now counts as collapsed
    with pytest.raises(SolverBreakdownError, match=r"time step .* fell below scene.time.dt_min"):
        Driver(sim, RunOutput(tmp_path), progress=False).run()
    _, meta = load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))
    assert meta["t"] == t_good == sim.t


def test_the_step_falls_back_through_the_chain_before_any_retry(tmp_path):
    """maxiter = 2: the requested solve fails in every step, GMRES + ILU (the chain's
    first link) takes over inside the step, so the driver retries nothing; the
    records say so, survive a checkpoint, and the summary counts them."""
    scene = poiseuille(t_end=0.03)
    scene.solver.maxiter = 2
    scene.solver.rtol = 1e-8  # beyond 2 iterations ("auto" is looser)
    sim = Simulation(scene)
    driver = Driver(sim, progress=False)
    driver.run()
    assert driver.retried_steps == []
    assert all(r.converged and r.fallbacks == ["gmres+ilu"] for r in sim.records)
    summary = run_summary(sim, driver)
    assert summary["solver"]["fallbacks"] == {"gmres+ilu": sim.steps}
    assert f"{sim.steps} fell back to gmres+ilu" in format_summary(summary)
    back = Simulation(poiseuille(t_end=0.03)).restore(*sim.state())
    assert [r.fallbacks for r in back.records] == [r.fallbacks for r in sim.records]
    # the same flow as a run solved with GMRES + ILU from the start, to the solver tolerance
    fb = poiseuille(t_end=0.03)
    fb.solver = dataclasses.replace(fb.solver, method="gmres", preconditioner="ilu", rtol=1e-8)
    reference = Simulation(fb)
    reference.run()
    assert all(r.fallbacks == [] for r in reference.records)
    v, v_ref = sim.particles.v, reference.particles.v
    assert np.linalg.norm(v - v_ref) <= 1e-6 * np.linalg.norm(v_ref)


def test_unconverged_steps_are_retried_with_the_fallback(tmp_path):
    scene = poiseuille(t_end=0.03)
    scene.solver.maxiter = 2  # qmr + jacobi cannot reach rtol 1e-8 in 2 iterations
    scene.solver.rtol = 1e-8
    scene.solver.fallback_chain = ()  # no chain in the step: the driver's retry takes over
    sim = Simulation(scene)
    accepted = []
    sim.observers.append(lambda s, r: accepted.append(r))
    driver = Driver(sim, progress=False)
    driver.run()
    assert sim.records == accepted  # one observer call per accepted step
    assert all(r.converged and r.iterations > 2 for r in sim.records)
    assert driver.retried_steps == list(range(1, sim.steps + 1))
    assert scene.solver.method == "qmr" and scene.solver.maxiter == 2  # restored after each retry
    # each retry starts from the kept state: the run equals one made with the fallback throughout
    fb = poiseuille(t_end=0.03)
    fb.solver = dataclasses.replace(fb.solver, method="gmres", preconditioner="ilu", rtol=1e-8)
    reference = Simulation(fb)
    reference.run()
    for k, v in reference.particles.arrays().items():
        np.testing.assert_array_equal(sim.particles.arrays()[k], v, err_msg=k)
    assert [r.iterations for r in sim.records] == [r.iterations for r in reference.records]
    assert "retried with the fallback" in format_summary(run_summary(sim, driver))


def test_a_solve_that_fails_with_the_fallback_too_stops_the_run(tmp_path):
    scene = poiseuille()
    scene.solver.maxiter = 2
    scene.solver.rtol = 1e-8  # beyond 2 iterations ("auto" is looser)
    scene.solver.fallback_chain = ()
    sim = Simulation(scene)
    fallback = {"method": "gmres", "preconditioner": "jacobi", "maxiter": 1}
    driver = Driver(sim, RunOutput(tmp_path), progress=False, fallback=fallback)
    with pytest.raises(SolverBreakdownError) as info:
        driver.run()
    msg = str(info.value)
    assert re.search(r"step 1 \(from t = 0\).*did not converge.*qmr \+ amg, maxiter 2", msg)
    assert "nor with the fallback" in msg and "gmres + jacobi, maxiter 1" in msg
    assert sim.steps == 0 and sim.records == []
    assert load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))[1]["steps"] == 0


def test_no_retry_without_a_fallback():
    scene = poiseuille()
    scene.solver.maxiter = 2
    scene.solver.rtol = 1e-8  # beyond 2 iterations ("auto" is looser)
    scene.solver.fallback_chain = ()
    with pytest.raises(SolverBreakdownError, match="did not converge"):
        Driver(Simulation(scene), progress=False, fallback=None).run()


@pytest.mark.parametrize(
    "error, status", [(KeyboardInterrupt, "interrupted"), (RuntimeError("boom"), "failed")]
)
def test_an_interrupt_or_error_checkpoints_the_last_good_state(tmp_path, error, status):
    sim = Simulation(taylor_green())

    def interrupt(s, r):
        if s.steps == 3:
            raise error

    sim.observers.append(interrupt)
    driver = Driver(sim, RunOutput(tmp_path), progress=False)
    with pytest.raises(type(error) if isinstance(error, Exception) else error):
        driver.run()
    assert driver.status == status and "checkpointed in" in driver.message
    assert status == "interrupted" or driver.message.startswith("RuntimeError: boom; stopped at")
    assert load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))[1]["steps"] == 2


def test_bad_fallback_and_end_time_are_rejected():
    sim = Simulation(poiseuille())
    with pytest.raises(InputError, match="unknown solver settings"):
        Driver(sim, fallback={"solver": "gmres"})
    with pytest.raises(InputError, match="method"):
        Driver(sim, fallback={"method": "nope"})
    sim.t = 0.5
    with pytest.raises(InputError, match="t_end"):
        Driver(sim, progress=False).run(0.25)


def test_progress_bar_reports_simulated_time_and_solver(capsys):
    sim = Simulation(poiseuille(t_end=0.02))
    Driver(sim, progress=True).run()
    err = capsys.readouterr().err
    assert "t = 0.02/0.02" in err and "steps/s" in err and "res " in err
    Driver(Simulation(poiseuille(t_end=0.02)), progress=False).run()
    assert capsys.readouterr().err == ""
