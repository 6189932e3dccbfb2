"""The projection step on assembled matrices: it cannot amplify, and what it is exact for.

At dt -> 0 a step is u -> M u, M = I - V^-1 C^T K^-1 C over the fluid velocities.
The tests build C and K the way the step does (:func:`isph.flow.projection.step_operators`)
for small scenes, lattice and jittered, and check M densely.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse as sp

from isph.flow.projection import StepState, step_operators
from isph.flow.projection.gauge import compatible_boundary_flux, pin
from isph.flow.projection.weights import row_sums, zero_row_sums
from isph.flow.scene import FluidBlock, Scene, TimeSettings
from isph.flow.simulation import Simulation
from isph.flow.walls import keep_inside

G = 9.81


def cavity(nx: int = 8, dim: int = 2, **kw) -> Scene:
    lo, hi = (0.0,) * dim, (1.0,) * dim
    walls = ("x-", "x+", "y-", "y+", "z-", "z+")[: 2 * dim]
    lid = "y+" if dim == 2 else "z+"
    return Scene(
        name="cavity", dim=dim, dx=1.0 / nx, domain=(lo, hi), fluid=[FluidBlock(lo, hi)],
        walls=walls, time=TimeSettings(t_end=1.0),
        effects={"viscosity": {"nu": 0.01},
                 "moving_walls": {"velocity": {lid: (1.0,) + (0.0,) * (dim - 1)}}},
        **kw,
    )  # fmt: skip


def tank(nx: int = 8) -> Scene:
    return Scene(
        name="tank", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 0.5))], walls=("x-", "x+", "y-"),
        effects={"gravity": {"g": (0.0, -G)}, "free_surface": {}}, rho0=1000.0,
        time=TimeSettings(t_end=1.0),
    )  # fmt: skip


def periodic_box(nx: int = 8) -> Scene:
    return Scene(
        name="box", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        effects={"periodic": {"axes": ["x", "y"]}}, time=TimeSettings(t_end=1.0),
    )  # fmt: skip


def shaken(sim: Simulation, amplitude: float, seed: int = 3) -> Simulation:
    """Displace the fluid by up to +-amplitude dx per axis (kept dx/4 off the walls)."""
    ps, scene = sim.particles, sim.scene
    rng = np.random.default_rng(seed)
    f = ps.fluid
    ps.x[f] += rng.uniform(-amplitude, amplitude, ps.x[f].shape) * scene.dx
    keep_inside(ps, scene.walls, scene.dx, 0.25 * scene.dx)
    for a in np.flatnonzero(sim.physics.periodic_axes(scene.dim)):
        ps.x[f, a] = scene.lo[a] + np.mod(ps.x[f, a] - scene.lo[a], scene.hi[a] - scene.lo[a])
    return sim


def operators(sim: Simulation):
    return step_operators(sim.particles, sim.scene, sim.physics, sim.t, 1e-3, StepState())


def step_matrix(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """(M, V) with M = I - V^-1 C^T K^-1 C densely (closed groups pinned)."""
    _, ops, _ = operators(sim)
    proj = ops.projection
    K, _ = pin(proj.K, np.zeros(proj.K.shape[0]), ops.groups)
    C = proj.C.toarray()
    v = np.repeat(proj.volume, proj.dim)
    M = np.eye(v.size) - (C.T / v[:, None]) @ np.linalg.solve(K.toarray(), C)
    return M, v


CASES = {
    "cavity lattice": lambda: Simulation(cavity()),
    "cavity jitter 0.1": lambda: shaken(Simulation(cavity()), 0.1),
    "cavity jitter 0.25": lambda: shaken(Simulation(cavity()), 0.25),
    "cavity jitter 0.5": lambda: shaken(Simulation(cavity()), 0.5),
    "eulerian cavity jitter 0.25": lambda: shaken(
        Simulation(dataclasses.replace(cavity(), effects={**cavity().effects, "eulerian": {}})),
        0.25,
    ),
    "tank with a free surface": lambda: Simulation(tank()),
    "tank jitter 0.25": lambda: shaken(Simulation(tank()), 0.25),
    "periodic box jitter 0.25": lambda: shaken(Simulation(periodic_box()), 0.25),
    "3D box": lambda: Simulation(cavity(4, dim=3)),
    "3D box jitter 0.25": lambda: shaken(Simulation(cavity(4, dim=3)), 0.25),
}


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("theta", [0.0, 0.01, 0.4, 0.5])
def test_the_step_cannot_amplify(name, theta):
    sim = CASES[name]()
    sim.scene.projection.stabilisation = theta
    M, v = step_matrix(sim)
    w = np.sqrt(v)
    assert np.linalg.norm(w[:, None] * M / w[None, :], 2) <= 1 + 1e-12
    eig = np.linalg.eigvals(M)
    assert np.abs(eig).max() <= 1 + 1e-12
    assert eig.real.min() >= -theta / (1 - theta) - 1e-9  # K >= (1 - theta) Q
    if theta == 0:  # then it is a projection: M^2 = M
        assert np.abs(M @ M - M).max() < 1e-9


CLOSED = ["cavity lattice", "cavity jitter 0.25", "periodic box jitter 0.25", "3D box jitter 0.25"]


@pytest.mark.parametrize("name", CLOSED)
def test_gradient_of_a_constant_vanishes_on_every_fluid_particle(name):
    sim = CASES[name]()
    _, ops, _ = operators(sim)
    proj = ops.projection
    assert proj.fluid.size == sim.particles.fluid.sum()
    g = proj.gradient(np.ones(proj.space.unknowns.size))
    scale = 1.0 / sim.scene.dx  # the gradient of a field of slope 1 per dx
    assert np.abs(g).max() < 1e-9 * scale


@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_of_a_linear_pressure_is_exact_on_a_lattice(dim):
    sim = Simulation(cavity(6 if dim == 2 else 4, dim=dim))
    _, ops, _ = operators(sim)
    x = sim.particles.x
    slope = np.arange(1.0, dim + 1.0)
    p = x @ slope
    g = ops.projection.gradient(p[ops.space.unknowns])
    # the wall particles' extrapolation is linear too, so this holds up to the walls
    np.testing.assert_allclose(g, np.broadcast_to(slope, g.shape), atol=1e-10)


def test_hydrostatic_pressure_is_reproduced_with_its_surface_level():
    """Tank: a linear pressure vanishing half a spacing above the top particles, the
    wall pressures extrapolated, balances the (well-balanced) gravity exactly."""
    sim = shaken(Simulation(tank()), 0.0)
    ctx, ops, data = operators(sim)
    ps, scene = sim.particles, sim.scene
    top = ps.x[ps.fluid, 1].max() + 0.5 * scene.dx
    p = scene.rho0 * G * (top - ps.x[:, 1])
    p_all = ops.space.extend(p[ops.space.unknowns], data.r)
    near = np.abs(ops.space.R).sum(axis=1).A1 > 0
    np.testing.assert_allclose(p_all[ps.fluid | near], p[ps.fluid | near], atol=1e-9 * p.max())
    force = ops.projection.gradient(p[ops.space.unknowns], data) / scene.rho0
    gravity = np.einsum("iab,b->ia", ctx.first_moments()[ps.fluid], (0.0, -G))
    np.testing.assert_allclose(force, gravity, atol=1e-9 * G)


@pytest.mark.parametrize("theta", [0.0, 0.4])
def test_the_divergence_constraint_holds_after_a_step(theta):
    """C u^{n+1} + c_B = (dt/rho) (Q - K) dp: zero to the solver tolerance with theta = 0."""
    scene = cavity(10)
    scene.projection.stabilisation = theta
    scene.solver.rtol = 1e-12
    sim = shaken(Simulation(scene), 0.2)
    sim.step()  # a flow and a pressure to start from
    dt = sim.next_dt(1.0)
    # the step's own operators: built from a copy of the state it starts from (the
    # zero-sum solve's start is the last step's)
    state = copy.deepcopy(sim.step_state)
    _, ops, data = step_operators(sim.particles, scene, sim.physics, sim.t, dt, state)
    proj = ops.projection
    sim.step()
    u = sim.particles.v[proj.fluid]
    dp = sim.step_state.increment[proj.space.unknowns]
    Cs = proj.C / np.sqrt(np.repeat(proj.volume, proj.dim))
    Q = Cs @ Cs.T
    defect = proj.divergence(u, data) + dt / scene.rho0 * ((proj.K.tocsr() - Q) @ dp)
    assert np.abs(defect).max() < 1e-8 * np.abs(data.c_b).max()
    if theta > 0:  # the stabilisation leaves a defect of its own
        assert np.abs(proj.divergence(u, data)).max() > 10 * np.abs(defect).max()


@pytest.mark.parametrize(("form", "theta"), [("standard", "auto"), ("incremental", 0.0)])
def test_inviscid_closed_box_never_gains_kinetic_energy(form, theta):
    """Lagrangian, no viscosity, no gravity, no shifting: 200 steps of a vortex in a box.

    Guaranteed where u^{n+1} = M u* (the standard form, and the incremental form
    with theta = 0, where M G p^n = 0); the incremental form with theta > 0 also
    carries (dt/rho) G K^-1 theta (S - Q) p^n, a decaying memory of the last
    pressure that can return energy (measured: up to 0.6 % in a step, theta = 0.4).
    """
    k = math.pi

    def vortex(x):
        return np.c_[np.sin(k * x[:, 0]) * np.cos(k * x[:, 1]),
                     -np.cos(k * x[:, 0]) * np.sin(k * x[:, 1])]  # fmt: skip

    scene = Scene(
        name="box", dim=2, dx=1 / 12, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("x-", "x+", "y-", "y+"),
        initial_velocity=vortex, time=TimeSettings(t_end=1e3, cfl=0.2),
    )  # fmt: skip
    scene.projection.form = form
    scene.projection.stabilisation = theta
    sim = Simulation(scene)
    energy = [sim.step().kinetic_energy for _ in range(200)]
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])


def test_tank_at_rest_stays_at_rest():
    """100 sqrt(H/g) of a tank at rest in hydrostatic equilibrium (2D, nx 8)."""
    scene = tank(8)
    H = 0.5
    scene.initial_pressure = lambda x: scene.rho0 * G * (H - x[:, 1])
    scene.time.t_end = 100 * math.sqrt(H / G)
    scene.effects["viscosity"] = {"nu": 1e-3}
    sim = Simulation(scene)
    fastest = 0.0
    while sim.t < scene.time.t_end:
        sim.step()
        fastest = max(fastest, float(np.abs(sim.particles.v[sim.particles.fluid]).max()))
    assert fastest < 1e-3 * math.sqrt(G * H)


@pytest.mark.parametrize("make", [periodic_box, tank], ids=["closed", "open"])
def test_zero_row_sums_iterative_matches_direct_and_pins_closed_groups(make):
    """A periodic box (one closed group: L_g singular) and a tank (walls and a free
    surface outside the rows): the iterative solve at the step's tolerance is the
    direct one's correction, and any solve, however loose, leaves zero row sums to
    round-off and F antisymmetric (what the solve leaves is settled exactly)."""
    from isph.flow.projection.weights import (
        ZeroSumSolver,
        bonet_lok_matrices,
        bonet_pair_weights,
        kernel_pair_weights,
    )
    from isph.operators import kernel_gradient_factor

    sim = shaken(Simulation(make(10)), 0.25)
    ps = sim.particles
    _, ops, _ = operators(sim)
    nl = ops.nl
    kgf = kernel_gradient_factor(nl)
    fluid = ps.fluid
    rows = np.zeros(nl.n, dtype=bool)
    rows[ops.space.unknowns] = True
    B, _ = bonet_lok_matrices(nl, kgf, ps.volume, fluid)
    F0 = bonet_pair_weights(nl, kernel_pair_weights(nl, kgf, ps.volume, fluid), B, fluid)
    before = np.abs(row_sums(nl, F0)[rows]).max()
    assert before > 1e-3 * np.abs(F0).max()  # there was something to correct
    F1 = F0.copy()
    zero_row_sums(nl, F1, rows)
    change = np.abs(F1 - F0).max()
    iterative = ZeroSumSolver()
    for rtol, close in [(iterative.rtol, 1e-3), (1e-2, 0.5)]:
        F2 = F0.copy()
        zero_row_sums(nl, F2, rows, ZeroSumSolver(rtol=rtol))
        assert np.abs(row_sums(nl, F2)[rows]).max() < 1e-13 * before
        assert 0 < np.abs(F2 - F1).max() < close * change  # near the smallest change
        # antisymmetric still: F_ij = -F_ji
        pairs = nl.rows()
        order = np.lexsort((nl.indices, pairs))
        back = np.lexsort((pairs, nl.indices))
        np.testing.assert_allclose(F2[order], -F2[back], atol=1e-15 * np.abs(F0).max())
    assert np.abs(row_sums(nl, F1)[rows]).max() < 1e-13 * before


@pytest.mark.parametrize("make", [periodic_box, tank], ids=["closed", "open"])
def test_the_zero_sum_graph_laplacian_is_the_subset_lists(make):
    """L_g built from the list's pattern in one pass: degree (every partner) on the
    diagonal, -1 between two rows, and the rows without an outside partner, as read
    from the neighbour list restricted to the rows (the reference)."""
    from isph.flow.projection.weights import graph_laplacian

    sim = shaken(Simulation(make(8)), 0.25)
    _, ops, _ = operators(sim)
    nl = ops.nl
    rows = np.zeros(nl.n, dtype=bool)
    rows[ops.space.unknowns] = True
    idx = np.flatnonzero(rows)
    L, inner = graph_laplacian(nl, rows)
    sub, kept = nl.subset(rows)
    assert np.array_equal(kept, idx)
    degree = nl.counts()[idx]
    ref = -sp.csr_matrix((np.ones(sub.nnz), sub.indices, sub.indptr), shape=(idx.size,) * 2)
    ref = ref + sp.diags_array(degree + 1.0)  # the self pair's -1 cancelled
    np.testing.assert_array_equal(L.toarray(), ref.toarray())
    np.testing.assert_array_equal(inner, sub.counts() == degree)
    assert inner.all() == (make is periodic_box)  # the box: one closed group


def test_wall_data_is_made_compatible_in_a_closed_cavity():
    sim = shaken(Simulation(cavity(10)), 0.2)
    ctx, ops, data = operators(sim)
    (group,) = ops.groups
    assert abs(data.c_b[group].sum()) < 1e-13 * np.abs(data.c_b).sum()
    # the data are a value: making the raw data compatible leaves them (and the
    # projection, which a fixed frame keeps between steps) as they were
    proj = ops.projection
    raw = proj.boundary_data(ctx.nl, ops.weights, sim.particles.v, data.r)
    before = raw.c_b.copy()
    assert abs(raw.c_b[group].sum()) > 1e-6 * np.abs(raw.c_b).sum()  # the lid corners
    made = compatible_boundary_flux(proj, ctx.nl, ops.weights, group, raw)
    np.testing.assert_array_equal(raw.c_b, before)
    np.testing.assert_array_equal(made.c_b, data.c_b)
    assert not hasattr(proj, "c_b")


@pytest.mark.parametrize("method", ["qmr", "cg", "gmres", "bicg", "cgs", "bicgstab"])
@pytest.mark.parametrize("preconditioner", ["jacobi", "amg", "ic"])
def test_every_registered_method_solves_the_pressure_system(method, preconditioner):
    """The step's K dp = b (a jittered cavity, one pinned group) through the solver
    registry, against a direct sparse solve."""
    import scipy.sparse.linalg as spla

    from isph.poisson import solve

    sim = shaken(Simulation(cavity(10)), 0.25)
    sim.step()  # a flow to project
    _, ops, data = operators(sim)
    proj = ops.projection
    u = sim.particles.v[proj.fluid]
    b = -proj.divergence(u, data)
    K, b = pin(proj.K, b, ops.groups)
    exact = spla.spsolve(K.tocsr().tocsc(), b)
    res = solve(K, b, method=method, preconditioner=preconditioner, rtol=1e-10)
    assert res.converged
    assert np.linalg.norm(res.x - exact) <= 1e-7 * np.linalg.norm(exact)


def test_spray_falls_freely_without_a_pressure_system():
    """Particles too far apart to be neighbours: every one is on the free surface, there
    are no pressure unknowns, and they fall with g (B = I, no pressure force)."""
    from isph.particles import FLUID, ParticleSet

    scene = Scene(
        name="spray", dim=2, dx=0.05, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.4, 0.4), (0.6, 0.6))],
        effects={"gravity": {"g": (0.0, -G)}, "free_surface": {}},
        time=TimeSettings(t_end=0.1, dt_max=1e-3),
    )  # fmt: skip
    x0 = np.array([[0.2, 0.8], [0.5, 0.8], [0.8, 0.7]])
    ps = ParticleSet.assemble(2, [(x0, FLUID, None, -1)], scene.rho0, scene.dx**2)
    sim = Simulation(scene, particles=ps)
    sim.run()
    t = sim.t
    assert np.isfinite(sim.particles.x).all() and np.isfinite(sim.particles.p).all()
    assert np.all(sim.records[-1].iterations == 0)
    # symplectic Euler: y = y0 - g dt^2 (k (k + 1) / 2) after k steps of dt
    k = sim.steps
    dt = t / k
    np.testing.assert_allclose(sim.particles.x[:, 1], x0[:, 1] - G * dt**2 * k * (k + 1) / 2,
                               rtol=0, atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(sim.particles.x[:, 0], x0[:, 0], atol=1e-14)


@pytest.mark.parametrize("periodic", [False, True])
def test_active_particles_hold_every_wall_particle_in_reach_of_the_fluid(periodic):
    """Against brute force: every wall particle within kappa h of a fluid particle is
    active (a superset is allowed), with the periodic minimum image."""
    from scipy.spatial import cKDTree

    from isph.flow.projection import active_particles

    scene = tank(16)
    if periodic:
        scene.walls = ("y-",)
        scene.effects = {**scene.effects, "periodic": {"axes": ["x"]}}
    sim = shaken(Simulation(scene), 0.3)
    ps = sim.particles
    active = active_particles(ps, scene, sim.physics)
    assert active[ps.fluid].all()
    reach = 2.0 * scene.h
    box = np.where(sim.physics.periodic_axes(2), scene.hi - scene.lo, 0.0)
    x = ps.x - scene.lo
    if periodic:
        x[:, 0] = np.mod(x[:, 0], box[0])
        tree = cKDTree(x[ps.fluid], boxsize=np.where(box > 0, box, 1e9))
    else:
        tree = cKDTree(x[ps.fluid])
    near = np.array([len(tree.query_ball_point(p, reach)) > 0 for p in x])
    wall = ~ps.fluid
    assert np.all(active[wall & near])
    if not periodic:  # the side walls above the water are left out
        assert not np.all(active[wall])


def test_the_shift_carry_is_exact_for_linear_fields_and_makes_no_new_extremum():
    """The carry phi + dr . grad phi of a linear velocity and pressure is phi(x + dr)
    wherever the support is inside the fluid (the limit leaves it alone); a noisy
    velocity's carried values stay within its range over each support."""
    from isph.flow.projection.step import _carry_fields
    from isph.operators import neighbour_range

    sim = shaken(Simulation(cavity(16)), 0.2)
    ctx, _, _ = operators(sim)
    ps, scene = sim.particles, sim.scene
    rng = np.random.default_rng(5)
    shift = np.where(ps.fluid[:, None], rng.uniform(-0.1, 0.1, ps.x.shape) * scene.dx, 0.0)
    A, c = np.array([[0.3, -1.2], [0.7, 0.4]]), np.array([2.0, -0.5])
    inner = ps.fluid & np.all((ps.x > 3.5 * scene.h) & (ps.x < 1 - 3.5 * scene.h), axis=1)
    for noise in (0.0, 0.3):
        v = ps.x @ A.T + 0.1 + noise * rng.standard_normal(ps.x.shape)
        p = ps.x @ c + 1.0 + noise * rng.standard_normal(ps.n)
        ps.v[:], ps.p[:] = v, p
        lo_v, hi_v = neighbour_range(ctx.nl, ctx.mirrored(v))
        _carry_fields(ps, scene, ctx, shift, v.copy(), p.copy())
        f = ps.fluid
        assert np.all((ps.v[f] >= lo_v[f]) & (ps.v[f] <= hi_v[f]))
        if noise == 0.0:
            moved = ps.x[inner] + shift[inner]
            np.testing.assert_allclose(ps.v[inner], moved @ A.T + 0.1, atol=1e-12)
            np.testing.assert_allclose(ps.p[inner], moved @ c + 1.0, atol=1e-12)
        else:  # the limit acted somewhere
            assert np.any(ps.v[f] == lo_v[f]) or np.any(ps.v[f] == hi_v[f])


def test_floating_groups_are_the_closed_connected_components():
    """Against scipy's connected components: a random permutation of three graph
    Laplacians (row sums zero: closed) and one with a grounded node (not closed)."""
    import scipy.sparse as sp

    from isph.flow.projection.gauge import floating_groups

    rng = np.random.default_rng(7)
    blocks = []
    for k, size in enumerate((5, 9, 4, 7)):
        a = sp.random(size, size, density=0.6, random_state=k)
        a = a + a.T + sp.diags(np.ones(size - 1), 1) + sp.diags(np.ones(size - 1), -1)
        lap = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
        if k == 1:
            lap = lap + sp.diags(np.r_[1.0, np.zeros(size - 1)])  # grounded: not closed
        blocks.append(lap)
    K = sp.block_diag(blocks).tocsr()
    perm = rng.permutation(K.shape[0])
    K = K[perm][:, perm].tocsr()
    ncomp, labels = sp.csgraph.connected_components(K, directed=False)
    expected = sorted(
        tuple(np.flatnonzero(labels == c))
        for c in range(ncomp)
        if np.allclose(K[labels == c].sum(axis=1), 0.0, atol=1e-12)
    )
    got = floating_groups(K)
    assert sorted(tuple(g) for g in got) == expected
    assert len(got) == 3 and sum(len(g) for g in got) == 5 + 4 + 7


def test_reused_preconditioners_label_their_unknowns_by_the_runs_particle_ids():
    """A step on the active part of a tank (the walls above the water left out) keys
    its kept preconditioners by the run's particle index, not the part's: the keys
    are the fluid particles off the surface, whatever wall particles sit before
    them in the part."""
    from isph.flow.projection import active_particles

    sim = Simulation(tank(16))
    ps = sim.particles
    order = np.argsort(ps.fluid, kind="stable")  # the walls first: part and run differ
    ps.permute(order)
    sim.step()
    sim.step()
    assert not active_particles(ps, sim.scene, sim.physics).all()
    key = sim.step_state.preconditioner.key
    assert key is not None and ps.fluid[key].all()
    assert ps.fluid.sum() - 3 * 16 <= key.size < ps.fluid.sum()  # less the surface
    zero_sum_key = sim.step_state.zero_sums.preconditioner.key
    assert zero_sum_key is not None and np.isin(zero_sum_key, np.flatnonzero(ps.fluid)).all()


def test_a_droplet_with_too_few_partners_flies_ballistically_and_keeps_its_energy():
    """Two fluid particles dx apart, far above a pool: each has one partner (fewer than
    MIN_NEIGHBOURS), so both are spray: u^{n+1} = u^n + dt g and x^{n+1} = x^n + dt
    u^{n+1} exactly (no pressure, viscosity or shift reaches them), each step counts
    them, their energy |v|^2 / 2 + g y never rises (symplectic Euler loses
    g^2 dt^2 / 2 a step) and they rejoin nothing before they land."""
    from isph.geometry import lattice
    from isph.particles import FLUID, WALL, ParticleSet

    scene = Scene(
        name="droplet", dim=2, dx=0.05, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 0.2))], walls=("x-", "x+", "y-"),
        effects={"gravity": {"g": (0.0, -G)}, "free_surface": {}, "viscosity": {"nu": 1e-3},
                 "shifting": {}},
        time=TimeSettings(t_end=1.0),
    )  # fmt: skip
    pool = Simulation(scene).particles
    drop = np.array([[0.40, 0.8], [0.45, 0.8]])
    pool_x = lattice((0.0, 0.0), (1.0, 0.2), scene.dx)
    walls = pool.x[~pool.fluid]
    ps = ParticleSet.assemble(
        2, [(np.vstack([pool_x, drop]), FLUID, None, -1),
            (walls, WALL, pool.normal[~pool.fluid], -1)], scene.rho0, scene.dx**2,
    )  # fmt: skip
    ps.wall[pool_x.shape[0] + 2 :] = pool.wall[~pool.fluid]
    ps.v[pool_x.shape[0] : pool_x.shape[0] + 2] = [(1.5, 2.0), (0.5, 2.5)]  # viscosity would act
    ps.extra["id"] = np.arange(ps.n, dtype=float)
    sim = Simulation(scene, particles=ps)
    x, v = drop.copy(), np.array([[1.5, 2.0], [0.5, 2.5]])
    e0 = 0.5 * (v**2).sum(1) + G * x[:, 1]
    for _ in range(20):
        rec = sim.step()
        v = v + rec.dt * np.array([0.0, -G])
        x = x + rec.dt * v
        at = np.flatnonzero(sim.particles.extra["id"] >= pool_x.shape[0])[:2]
        order = np.argsort(sim.particles.extra["id"][at])
        at = at[order]
        assert rec.spray >= 2
        np.testing.assert_allclose(sim.particles.x[at], x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.particles.v[at], v, rtol=0, atol=1e-12)
    e = 0.5 * (v**2).sum(1) + G * x[:, 1]
    assert np.all(e < e0)
    assert sim.summary()["spray_max"] == max(r.spray for r in sim.records) >= 2
