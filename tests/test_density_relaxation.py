"""Density relaxation (isph.flow.physics.density_relaxation): the concentration sum
against a brute-force one, and the relaxation rate against its definition."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from isph.errors import InputError
from isph.flow.build import build_particles
from isph.flow.physics import Physics
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.kernels import get_kernel, lattice_concentration
from isph.neighbours import find_neighbours
from isph.operators import shepard_sum

DX = 1 / 20
TAU = 10.0


def test_shepard_sum_matches_a_brute_force_sum():
    rng = np.random.default_rng(3)
    x = rng.random((300, 2))
    h, volume = 0.08, rng.uniform(0.5, 1.5, 300) * 1e-3
    nl = find_neighbours(x, h, support=3.0)
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    expected = (get_kernel("quartic").W(r, h, 2) * volume[None, :]).sum(axis=1)
    np.testing.assert_allclose(shepard_sum(nl, volume), expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_concentration_is_the_sum_at_an_interior_lattice_point(dim):
    n = 9
    axes = [np.arange(n) * 1.0] * dim
    x = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    nl = find_neighbours(x, 1.3, support=3.0)
    centre = int(np.flatnonzero((x == n // 2).all(axis=1))[0])
    c = shepard_sum(nl, 1.0)[centre]
    assert c == pytest.approx(lattice_concentration("quartic", dim, 1.3), rel=1e-12)
    assert abs(c - 1.0) < 0.01  # the kernel is normalised up to its lattice error


def _box(effects: dict) -> Scene:
    """A doubly periodic box translating at u = (1, 0)."""
    return Scene(
        name="box", dim=2, dx=DX, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        effects={"periodic": {"axes": ["x", "y"]}, **effects},
        initial_velocity=lambda x: np.tile([1.0, 0.0], (len(x), 1)),
        time=TimeSettings(t_end=1.0),
    )  # fmt: skip


def _concentration_mode(sim: Simulation) -> float:
    """Amplitude of the first Fourier mode in x of C / C_0 - 1 over the fluid."""
    ps, scene = sim.particles, sim.scene
    nl = find_neighbours(ps.x, scene.h, support=3.0, periodic=np.array([True, True]),
                         box=(scene.lo, scene.hi))  # fmt: skip
    e = shepard_sum(nl, ps.volume) / lattice_concentration("quartic", 2, scene.h_factor) - 1
    phase = 2 * np.pi * ps.x[:, 0]
    return 2 * float(np.hypot((e * np.cos(phase)).mean(), (e * np.sin(phase)).mean()))


def _decay(effects: dict) -> tuple[np.ndarray, float]:
    """The mode's amplitude at t = 0, 0.25, .., 1 of particles crowded by a sine in x,
    and the largest departure of the velocity from the uniform (1, 0) at the end."""
    scene = _box(effects).check()
    ps = build_particles(scene, Physics(scene))
    ps.x[:, 0] += 0.15 * DX * np.sin(2 * np.pi * ps.x[:, 0])
    sim = Simulation(scene, particles=ps)
    out = [_concentration_mode(sim)]
    for k in range(1, 5):
        sim.run(0.25 * k)
        out.append(_concentration_mode(sim))
    f = sim.particles.fluid
    return np.array(out), float(np.abs(sim.particles.v[f] - [1.0, 0.0]).max())


def test_without_the_term_the_error_is_carried_unchanged():
    plain, drift = _decay({})
    assert plain[0] > 0.03
    np.testing.assert_allclose(plain, plain[0], rtol=1e-9)
    assert drift < 1e-12


@pytest.mark.parametrize("on", ["positions", "velocity"])
def test_the_concentration_error_decays_at_the_stated_rate(on):
    """dC/dt = -C div w with the asked-for div w = (C / C_0 - 1) U / (tau h): a smooth
    error decays like exp(-U t / (tau h)).  Moving the positions leaves the uniform
    velocity exactly as it was; moving the velocity leaves the compression in it."""
    relaxed, drift = _decay({"density_relaxation": {"tau": TAU, "on": on}})
    t = np.linspace(0.0, 1.0, 5)
    rate = -np.polyfit(t, np.log(relaxed), 1)[0]
    assert rate == pytest.approx(1.0 / (TAU * 1.3 * DX), rel=0.03)
    if on == "positions":
        assert drift < 1e-12
    else:
        assert drift > 1e-4


def test_the_move_is_solved_to_its_own_tolerance():
    """The positions form's solve stops at the term's rtol (looser than the pressure's),
    the velocity form has no solve of its own; at a tight rtol the decay is the same."""
    (term,) = Physics(_box({"density_relaxation": {}})).position_sources()
    assert term.source_rtol == 1e-2
    assert Physics(_box({"density_relaxation": {"on": "velocity"}})).position_sources() == []
    loose, _ = _decay({"density_relaxation": {"tau": TAU}})
    tight, _ = _decay({"density_relaxation": {"tau": TAU, "rtol": 1e-10}})
    np.testing.assert_allclose(loose, tight, rtol=0.01)


def test_an_unnamed_term_is_never_asked():
    physics = Physics(_box({}))
    assert physics.divergence_source(None, on="positions") is None
    assert physics.divergence_source(None, on="velocity") is None


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="tau"):
        Physics(_box({"density_relaxation": {"tau": 0.0}}))
    with pytest.raises(InputError, match="on"):
        Physics(_box({"density_relaxation": {"on": "pressure"}}))
    with pytest.raises(InputError, match="rtol"):
        Physics(_box({"density_relaxation": {"rtol": 1.0}}))
    with pytest.raises(InputError, match="eulerian"):
        Physics(_box({"density_relaxation": {}, "eulerian": {}}))


def test_the_term_keeps_its_move_potential_through_sorts_and_checkpoints():
    """The positions form's warm start is the term's own memory (by the run's particle
    index): the step keeps every unknown's psi there, a sort of the particles relabels
    it with them, a saved state carries it, and a state saved when the step state held
    it (``state.relaxation``, before the term did) loads into the term."""
    from isph.flow.physics.memory import ParticleMemory

    sim = Simulation(_box({"density_relaxation": {"tau": TAU}}))
    sim.step()
    sim.step()
    (term,) = sim.physics.position_sources()
    psi = term.potential.get(np.arange(sim.particles.n))
    assert np.abs(psi).max() > 0 and np.array_equal(term.potential.ids, np.arange(sim.particles.n))
    # a sort: particle k of the new order is old particle order[k], and so is its psi
    order = np.random.default_rng(1).permutation(sim.particles.n)
    term.permute(order)
    np.testing.assert_array_equal(term.potential.get(np.arange(order.size)), psi[order])
    term.permute(np.argsort(order))
    # a saved state, and one written before the term kept its memory
    arrays, meta = sim.state()
    assert "physics.density_relaxation.values" in arrays and "state.relaxation" not in arrays
    after = copy.deepcopy(sim)
    after.step()
    for old_style in (False, True):
        if old_style:
            arrays = {k: v for k, v in arrays.items() if not k.startswith("physics.")}
            arrays["state.relaxation"] = psi
            meta = {k: v for k, v in meta.items() if k != "physics"}
        back = Simulation(sim.scene).restore(arrays, meta)
        np.testing.assert_array_equal(back.physics.position_sources()[0].potential.get(
            np.arange(sim.particles.n)), psi)  # fmt: skip
        back.step()
        np.testing.assert_array_equal(back.particles.x, after.particles.x)
    # the memory answers zero for a particle it holds nothing of, None before any
    mem = ParticleMemory()
    assert mem.get(np.arange(3)) is None
    mem.set(np.array([5, 2]), np.array([1.0, 2.0]))
    np.testing.assert_array_equal(mem.get(np.array([2, 3, 5, 9])), [2.0, 0.0, 1.0, 0.0])
