"""Re-sorting moving particles along a Morton curve (isph.flow.order)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from isph.apps.scenes import cavity as cav
from isph.apps.scenes import dam_break
from isph.flow import order
from isph.flow.invariants import InvariantCheck, InvariantError
from isph.flow.projection.weights import ZeroSumSolver
from isph.flow.simulation import Simulation
from isph.neighbours import find_neighbours


def _index_spread(x: np.ndarray, h: float) -> float:
    """Mean |i - j| over the neighbour pairs of the points `x`."""
    nl = find_neighbours(x, h)
    rows = np.repeat(np.arange(nl.n), np.diff(nl.indptr))
    return float(np.abs(rows - nl.indices).mean())


def test_the_morton_order_brings_neighbours_together() -> None:
    g = (np.arange(64) + 0.5) / 64
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    shuffled = x[np.random.default_rng(0).permutation(len(x))]
    sorted_ = shuffled[order.spatial_order(shuffled)]
    spread, before, lattice = (_index_spread(y, 1.3 / 64) for y in (sorted_, shuffled, x))
    # measured: 65 against 1,297 shuffled and 32 in lattice order (Morton's jumps between
    # quadrants cost a factor 2)
    assert spread < 2.5 * lattice and before > 15 * spread, (spread, before, lattice)
    assert sorted(map(tuple, sorted_)) == sorted(map(tuple, shuffled))  # a permutation


def _run(every: int, steps: int, monkeypatch) -> Simulation:
    monkeypatch.setattr(order, "REORDER_EVERY", every)
    scene = cav.make_scene(12, 400.0, 10.0)
    scene = replace(scene, solver=replace(scene.solver, rtol=1e-12))
    sim = Simulation(scene)
    for _ in range(steps):
        sim.step()
    return sim


def test_a_resorted_run_is_the_same_run_particle_by_particle(monkeypatch) -> None:
    """The cavity (Lagrangian, Adams-Bashforth 2, warm-started solves; nx 12, Re 400,
    pressure rtol 1e-12) re-sorted every 7 steps against never, 30 steps: the same
    particles (by id) in the same state, to the solvers' tolerances."""
    plain, sorted_ = _run(10**9, 30, monkeypatch), _run(7, 30, monkeypatch)
    ids = sorted_.particles.extra["id"]
    assert not np.array_equal(ids, np.arange(ids.size))  # it did re-sort
    back = np.argsort(ids)
    # measured: x 5.2e-7, v 3.2e-6, p 2.0e-5 (the density relaxation stops at rtol 1e-2,
    # and its iterates depend on the summation order); with the step memory left in the
    # old order: 6.7e-4, 4.7e-3, 5.9e-3
    for name, bound in (("x", 1e-5), ("v", 5e-5), ("p", 5e-4), ("kind", 0), ("m", 0)):
        a, b = getattr(plain.particles, name), getattr(sorted_.particles, name)[back]
        assert np.abs(b - a).max() <= bound, (name, np.abs(b - a).max())


def test_a_resorted_free_surface_run_is_the_same_run(monkeypatch) -> None:
    """The dam break (free surface, gravity, incremental pressure; nx 10, pressure and
    zero-sum rtol 1e-12: a Krylov solution depends on the order to its tolerance)
    re-sorted every 7 steps against never, 40 steps (before the impact): the surface
    flags and every other field the same by id."""
    runs = []
    for every in (10**9, 7):
        monkeypatch.setattr(order, "REORDER_EVERY", every)
        scene = dam_break.make_scene(10, 10.0, dim=2)
        sim = Simulation(replace(scene, solver=replace(scene.solver, rtol=1e-12)))
        sim.step_state.zero_sums = ZeroSumSolver(rtol=1e-12)
        for _ in range(40):
            sim.step()
        runs.append(sim)
    plain, sorted_ = (r.particles for r in runs)
    back = np.argsort(sorted_.extra["id"])
    assert not np.array_equal(back, np.arange(back.size))
    # measured: x 2.4e-11, v 1.6e-10, p 9.3e-6 (of 1.8e4), divergence 3.5e-10
    for name, bound in (("x", 1e-8), ("v", 1e-7), ("p", 1e-2), ("kind", 0), ("m", 0)):
        a, b = getattr(plain, name), getattr(sorted_, name)[back]
        assert np.abs(b - a).max() <= bound, (name, np.abs(b - a).max())
    assert np.array_equal(plain.extra["free_surface"], sorted_.extra["free_surface"][back])
    assert plain.extra["free_surface"].any()


def test_the_invariant_check_follows_particles_through_a_resort(monkeypatch) -> None:
    monkeypatch.setattr(order, "REORDER_EVERY", 3)
    sim = Simulation(cav.make_scene(10, 100.0, 1.0))
    check = InvariantCheck(sim)
    sim.observers.append(check)
    for _ in range(7):  # two re-sorts: masses compared by id pass
        sim.step()
    ps = sim.particles
    k = int(np.flatnonzero(ps.kind == 0)[5])
    assert ps.extra["id"][k] != k  # its place changed: the message must give the id
    ps.m[k] *= 1.0 + 1e-12
    with pytest.raises(InvariantError, match=f"mass of particle {ps.extra['id'][k]} changed"):
        check(sim)
    ps.m[k] = check.mass[np.searchsorted(check.fluid, ps.extra["id"][k])]
    ps.v[k, 0] = np.nan
    with pytest.raises(InvariantError, match=f"non-finite v .* at particle {ps.extra['id'][k]}$"):
        check(sim)


def test_fixed_particles_keep_their_order(monkeypatch) -> None:
    monkeypatch.setattr(order, "REORDER_EVERY", 2)
    sim = Simulation(cav.make_scene(10, 100.0, 1.0, frame="eulerian"))  # fixed particles
    x0 = sim.particles.x.copy()
    for _ in range(5):
        sim.step()
    np.testing.assert_array_equal(sim.particles.x, x0)
    np.testing.assert_array_equal(sim.particles.extra["id"], np.arange(x0.shape[0]))
