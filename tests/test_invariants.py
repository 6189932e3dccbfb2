"""The per-step invariant check: each violation stops the run naming step and particle."""

from __future__ import annotations

import numpy as np
import pytest
import tiny_scenes

from isph.flow.invariants import InvariantCheck, InvariantError
from isph.flow.simulation import Simulation
from isph.particles import FLUID


def _checked(scene):
    sim = Simulation(scene)
    check = InvariantCheck(sim)
    sim.observers.append(check)
    return sim, check


def test_a_sound_run_passes_every_step() -> None:
    sim, _ = _checked(tiny_scenes.poiseuille(t_end=0.1))
    sim.run()
    assert sim.steps >= 2 and sim.t == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        (lambda ps, k: ps.v.__setitem__((k, 0), np.nan), "non-finite v after step 1"),
        (lambda ps, k: ps.p.__setitem__(k, np.inf), "non-finite p after step 1"),
        (lambda ps, k: ps.m.__setitem__(k, ps.m[k] * (1 + 1e-15)), "mass not conserved"),
        (lambda ps, k: ps.x.__setitem__((k, 1), -0.01), "fluid inside the y- wall"),
        (lambda ps, k: ps.kind.__setitem__(k, 1), "mass not conserved"),
    ],
)
def test_each_violation_names_the_step_and_the_particle(spoil, message) -> None:
    sim, check = _checked(tiny_scenes.poiseuille(t_end=1.0))
    sim.step()
    ps = sim.particles
    k = int(np.flatnonzero(ps.kind == FLUID)[7])
    spoil(ps, k)
    with pytest.raises(InvariantError, match=message) as err:
        check(sim)
    if "fluid particles" not in str(err.value):
        assert f"particle {k}" in str(err.value)


def test_a_violation_stops_the_run_with_the_last_good_state_saved(tmp_path, monkeypatch) -> None:
    import isph.flow.simulation
    from isph.errors import SolverBreakdownError
    from isph.flow.driver import Driver
    from isph.flow.run_output import RunOutput
    from isph.io import latest_checkpoint, load_checkpoint

    real, k = isph.flow.simulation.advance, 4

    def advance(ps, scene, physics, t, dt, state):
        rec = real(ps, scene, physics, t, dt, state)
        if len(sim.records) == k - 1:  # this is step k: push a fluid particle through y-
            ps.x[np.flatnonzero(ps.kind == FLUID)[0], 1] = -0.02
        return rec

    monkeypatch.setattr(isph.flow.simulation, "advance", advance)
    sim, _ = _checked(tiny_scenes.poiseuille(t_end=1.0))
    driver = Driver(sim, RunOutput(tmp_path, every=0.0, checkpoint_every=0.0), progress=False)
    with pytest.raises(SolverBreakdownError, match=f"fluid inside the y- wall after step {k} "):
        driver.run()
    assert sim.steps == k - 1  # back at the last good state, which the checkpoint holds
    _, meta = load_checkpoint(latest_checkpoint(tmp_path / "checkpoints"))
    assert meta["steps"] == k - 1
