"""One step of incompressible SPH with the exact (Galerkin) projection.

Per step, with the operators built at the positions x^n:

1. neighbours of every particle (fluid and wall), wall velocities at t^{n+1}
   (moving walls) and the free surface, if the scene names those effects;
2. pair weights F (:mod:`~isph.flow.projection.weights`), the pressure space
   p_all = R p_I + r (:mod:`~isph.flow.projection.pressure_space`) and the projection
   C, c_B, K = Q + eps S (:mod:`~isph.flow.projection.galerkin`);
3. predictor u* = u^n + dt a(u^n), a the sum of the named non-pressure terms
   (Adams-Bashforth 2 by default);
4. projection, incremental (Goda 1979) unless the scene has walls and no gravity,

       u_hat = u* - (dt/rho) G p^n
       K dp  = -(rho/dt) (C u_hat + c_B - s)
       u^{n+1} = u_hat - (dt/rho) G dp,   p^{n+1} = p^n + dp

   where it is standard (p^n = 0, Chorin's projection; ``projection.form``,
   :class:`isph.flow.scene.ProjectionSettings`); s = 0 unless a named term asks
   for a divergence (``density_relaxation``).  K is
   symmetric positive definite once a closed domain's constant is pinned; it goes
   to the scene's backend (``solver.backend``: isph's methods, QMR by default,
   whose sign-symmetric form costs what CG costs, or PETSc) through the scene's
   fallback chain (``solver.fallback_chain``: GMRES + ILU, then a direct solve
   for a solve that fails; the links used are in ``StepRecord.fallbacks``);
5. shifting (if named), carrying u and p along to first order;
6. advection x^{n+1} = x^n + dt u^{n+1} + dx_shift, periodic wrap; fluid
   particles stay at least ``MIN_WALL_GAP`` dx from wall faces.

At dt -> 0 the step is u -> M u with M = I - V^-1 C^T K^-1 C, V-self-adjoint
with spectrum in [0, 1] for any positions: it cannot amplify.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ...errors import SolverBreakdownError
from ...kernels import get_kernel
from ...neighbours import NeighbourList, find_neighbours
from ...operators import apply_weights, neighbour_range
from ...particles import FLUID, WALL, ParticleSet
from ...poisson import ConvergenceWarning, SolveResult, solve
from ...poisson.tolerance import AUTO, step_rtol
from .. import energy
from ..physics import Physics
from ..physics.free_surface import Surface
from ..physics.memory import ParticleMemory
from ..scene import Scene
from ..walls import ghost_velocities, keep_inside, mirror_offsets, slip_reflections
from .active import active_particles
from .context import StepContext
from .galerkin import (
    BoundaryData,
    Projection,
    build_projection,
    compact_laplacian,
    difference_gradient,
)
from .gauge import compatible_boundary_flux, floating_groups, pin
from .pressure_space import PressureSpace, pressure_space, surface_pressure
from .state import StepState
from .weights import MIN_NEIGHBOURS, ZeroSumSolver, pair_weights

__all__ = [
    "MIN_WALL_GAP",
    "STAGES",
    "StepContext",
    "StepOperators",
    "StepRecord",
    "advance",
    "ghost_field",
    "projection_form",
    "spray_particles",
    "step_operators",
    "time_step",
    "wrap",
]

#: the stages of a step's time split (StepRecord.timings): the neighbour search; the pair
#: weights and wall fits; the projection operators, their boundary data and the solve's
#: set-up (preconditioner); the Krylov iterations; everything else
STAGES = ("neighbours", "operators", "assembly", "solve", "rest")


class StageTimer:
    """The wall time of a step's stages (:data:`STAGES` but "rest"), summed over every
    ``with timer.stage(name):`` block of the step; ``times`` is the record's split."""

    def __init__(self) -> None:
        self.times = dict.fromkeys(STAGES[:-1], 0.0)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] += time.perf_counter() - t0

#: closest approach of a fluid particle to a wall face, in dx (the initial gap is 1/2)
MIN_WALL_GAP = 0.25


@dataclass
class StepRecord:
    """What one step did and cost.

    ``iterations`` counts every attempt of the pressure solve (the "solve" timing
    also holds the density relaxation's solve, when a scene names it); ``fallbacks`` names
    the links of the fallback chain it needed, in order (empty when the
    requested method and preconditioner converged); ``rtol`` is the tolerance it
    was solved to (the scene's, its "auto" resolved); ``energy`` holds the fluid's
    energy books of the step (:mod:`isph.flow.energy`: "start", "end", the entries
    and the "residual" they leave); ``spray`` counts the fluid particles that moved
    ballistically (:func:`spray_particles`); ``forces`` the force and moment on every
    solid (:func:`isph.flow.forces.solid_forces`, empty without solids); ``mass`` the
    fluid's mass after the step, of which ``mass_in`` entered and ``mass_out`` left
    through open boundaries in it.
    """

    t: float
    dt: float
    iterations: int
    residual: float
    converged: bool
    max_div: float
    kinetic_energy: float
    timings: dict[str, float] = field(default_factory=dict)
    fallbacks: list[str] = field(default_factory=list)
    rtol: float = math.nan
    energy: dict[str, float] = field(default_factory=dict)
    spray: int = 0
    forces: dict[str, float] = field(default_factory=dict)
    mass: float = math.nan
    mass_in: float = 0.0
    mass_out: float = 0.0


def time_step(ps: ParticleSet, scene: Scene, physics: Physics) -> float:
    """dt = min(cfl h / max|u|, the terms' limits (viscous, body force), dt_max).

    max|u| runs over fluid and wall particles (a moving lid sets the pace).
    """
    speed = ps.max_speed()
    dt = scene.time.dt_max
    if speed > 0:
        dt = min(dt, scene.time.cfl * scene.h / speed)
    dt = min(dt, physics.dt_limit(scene, ps))
    if not np.isfinite(dt):
        raise SolverBreakdownError(
            "no time-step limit: the fluid is at rest and no term limits dt; set scene.time.dt_max"
        )
    return dt


@dataclass
class StepOperators:
    """The position-dependent operators of a step (kept by fixed frames)."""

    nl: NeighbourList
    kgf: np.ndarray
    weights: np.ndarray
    space: PressureSpace
    projection: Projection
    groups: list[np.ndarray]


def advance(
    ps: ParticleSet, scene: Scene, physics: Physics, t: float, dt: float, state: StepState
) -> StepRecord:
    """Advance the particles by one step (in place); see the module docstring.

    Only the fluid and the wall particles within reach of it take part (a tank's
    walls above the water, or far from it in 3D, are most of its particles); the
    others follow their wall's motion.
    """
    t_start = time.perf_counter()
    active = active_particles(ps, scene, physics)
    if active.all():
        rec = _advance(ps, scene, physics, t, dt, state)
    else:
        idx = np.flatnonzero(active)
        part = ps.take(idx)
        part_state = state.restricted(idx)
        rec = _advance(part, scene, physics, t, dt, part_state)
        ps.put(idx, part)
        state.absorb(part_state, idx, ps.n)
        idle = ~active
        walls = StepContext.start(scene, ps, t, dt, None, u=ps.v)
        physics.wall_velocity(walls)  # idle walls move with their wall
        ps.x[idle] += walls.wall_displacement[idle]
    _exchange(ps, physics, t + dt, rec)
    return _timed(rec, t_start)


def _exchange(ps: ParticleSet, physics: Physics, t: float, rec: StepRecord) -> None:
    """The open boundaries' exchange after the step: the fluid mass and the mechanical
    energy that entered and left, booked in `rec` (E at the step's end is the new
    fluid's), and each particle's part in it in ``extra["open"]`` (+1 entered, -1
    left)."""
    if not physics.provides("exchange"):
        return
    before = (ps.m.copy(), ps.x.copy(), ps.v.copy())  # a particle that leaves is parked
    changes = physics.exchange(ps, t)
    entered = np.concatenate([c.entered for c in changes])
    left = np.concatenate([c.left for c in changes])
    g = physics.body_force(ps.dim)
    m0, x0, v0 = before
    e_in = energy.mechanical(ps.m[entered], ps.x[entered], ps.v[entered], g)
    e_out = energy.mechanical(m0[left], x0[left], v0[left], g)
    rec.mass_in, rec.mass_out = float(ps.m[entered].sum()), float(m0[left].sum())
    rec.mass = float(ps.m[ps.kind == FLUID].sum())
    if rec.energy:
        rec.energy["open.in"], rec.energy["open.out"] = e_in, -e_out
        rec.energy["end"] += e_in - e_out
    flags = np.zeros(ps.n, dtype=np.int8)
    flags[entered], flags[left] = 1, -1
    ps.extra["open"] = flags


def _timed(rec: StepRecord, t_start: float) -> StepRecord:
    """The step's "rest": its whole time less the other stages."""
    rec.timings["rest"] = 0.0
    rec.timings["rest"] = time.perf_counter() - t_start - sum(rec.timings.values())
    return rec


@dataclass
class _Step:
    """What every stage of one step reads: the particles (changed in place by the
    last stage only), the scene, its physics, the time, the run's step memory, the
    stage timer and the periodic axes."""

    ps: ParticleSet
    scene: Scene
    physics: Physics
    t: float
    dt: float
    state: StepState
    timer: StageTimer
    periodic: np.ndarray | None

    @classmethod
    def of(cls, ps, scene, physics, t, dt, state) -> _Step:
        return cls(ps, scene, physics, t, dt, state, StageTimer(), _periodic(physics, scene))


@dataclass
class _Prediction:
    """The predictor's output: u^n (every particle) and u* (the fluid, f_idx order), the
    terms' accelerations and their scheme's sum, the body force g, the spray, and the
    energy books (opened here, added to by the later stages)."""

    u_old: np.ndarray
    u_star: np.ndarray
    accels: dict[str, np.ndarray]
    accel: np.ndarray
    g: np.ndarray
    spray: np.ndarray
    books: dict[str, float]


@dataclass
class _Correction:
    """The projection's output: u^{n+1} on the fluid, the pressure of every particle,
    the solve's result and tolerance, and the divergence left on the unknowns."""

    u_new: np.ndarray
    p_all: np.ndarray
    result: SolveResult
    rtol: float
    divergence: np.ndarray


def _advance(
    ps: ParticleSet, scene: Scene, physics: Physics, t: float, dt: float, state: StepState
) -> StepRecord:
    """The algorithm of the module docstring, one named stage each."""
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} before the step at t = {t:.6g}")
    step = _Step.of(ps, scene, physics, t, dt, state)
    u_old = ps.v.copy()
    ctx, geo, data = _prepare(step)  # 1-2: neighbours, surface, operators, boundary data
    ub = ps.v.copy()  # wall velocities at t^{n+1}
    pred = _predict(step, ctx, geo, u_old)  # 3
    corr = _project(step, ctx, geo, pred, data)  # 4
    _shift_and_advect(step, ctx, geo, pred, corr, ub)  # 5-6
    return StepRecord(
        t=t + dt,
        dt=dt,
        iterations=corr.result.iterations,
        residual=corr.result.residual_norm,
        converged=corr.result.converged,
        max_div=float(np.abs(corr.divergence).max()) if corr.divergence.size else 0.0,
        kinetic_energy=ps.kinetic_energy(),
        timings=step.timer.times,
        fallbacks=list(corr.result.fallbacks),
        rtol=corr.rtol,
        energy=pred.books,
        spray=int(pred.spray.sum()),
        mass=float(ps.m[ps.kind == FLUID].sum()),
    )


def _predict(step: _Step, ctx: StepContext, geo: StepOperators, u_old: np.ndarray) -> _Prediction:
    """u* = u^n + dt a*, a* the time scheme's sum of the named terms' accelerations
    (the spray's the body force alone); opens the step's energy books."""
    ps, physics, dt = step.ps, step.physics, step.dt
    f_idx = geo.projection.fluid
    m, g = ps.m[f_idx], physics.body_force(ps.dim)
    books = {"start": energy.mechanical(m, ps.x[f_idx], u_old[f_idx], g)}
    spray = spray_particles(ctx)
    accels = _ballistic(physics.accelerations(ctx), spray, physics.names_providing("body_force"), g)
    accel = sum(accels.values(), np.zeros_like(ps.v))
    accel = step.state.time_scheme(step.scene.time.scheme).extrapolate(accel, ps.kind == FLUID, dt)
    accel[spray] = g  # no history
    u_star = u_old[f_idx] + dt * accel[f_idx]
    return _Prediction(u_old, u_star, accels, accel, g, spray, books)


def _project(
    step: _Step, ctx: StepContext, geo: StepOperators, pred: _Prediction, data: BoundaryData
) -> _Correction:
    """The pressure right-hand side from u_hat, the solve of K dp, the correction of
    the fluid's velocity and the pressure of every particle (set on the particles)."""
    ps, scene, dt, state = step.ps, step.scene, step.dt, step.state
    proj, space = geo.projection, geo.space
    f_idx = proj.fluid
    rho = scene.rho0
    form = projection_form(scene, step.physics)
    p_old = ps.p[space.unknowns] if form == "incremental" else np.zeros(space.unknowns.size)
    u_hat = pred.u_star - dt / rho * proj.gradient(p_old, data)
    b = -(rho / dt) * proj.divergence(u_hat, data)
    source = step.physics.divergence_source(ctx, on="velocity")
    if source is not None:
        b += (rho / dt) * _compatible(source[space.unknowns], geo.groups)
    rtol = _rtol(scene, state, geo.nl, ps.p, space.unknowns)
    res = _solve(step, geo, b, rtol, _on_unknowns(state.increment, space))
    dp = res.x
    u_new = proj.correct(u_hat, dp, dt, rho)
    drops = pred.spray[f_idx]
    u_new[drops] = pred.u_star[drops]  # the pressure does not reach a droplet
    p_unknown = p_old + dp
    for group in geo.groups:  # a closed domain's pressure has zero mean
        v = space.volume_of(group, ps.volume)
        p_unknown[group] -= (v * p_unknown[group]).sum() / v.sum()
    state.increment = _on_particles(dp, space)
    div_after = proj.divergence(u_new, data) / ps.volume[space.unknowns]
    p_all = space.extend(p_unknown, data.r)
    ps.extra["divergence"] = np.zeros(ps.n)
    ps.extra["divergence"][space.unknowns] = div_after
    if ctx.surface_mask is not None:
        ps.extra["spray"] = pred.spray.astype(np.int8)
    ps.p[:] = p_all
    ps.v[f_idx] = u_new
    _book_works(pred.books, ps.m[f_idx], pred.u_old[f_idx], u_new, pred.u_star, pred.accels,
                pred.accel[f_idx], f_idx, dt)  # fmt: skip
    return _Correction(u_new, p_all, res, rtol, div_after)


def _shift_and_advect(
    step: _Step, ctx: StepContext, geo: StepOperators, pred: _Prediction, corr: _Correction,
    ub: np.ndarray,
) -> None:
    """The shift (with the fields carried along it) and the divergence source's move,
    x^{n+1} = x^n + dt u^{n+1} + shift, the walls' motion, the clamp and the periodic
    wrap; closes the energy books."""
    ps, scene, physics, dt = step.ps, step.scene, step.physics, step.dt
    space, f_idx = geo.space, geo.projection.fluid
    fluid = ps.kind == FLUID
    m, g, books = ps.m[f_idx], pred.g, pred.books
    x_old = ps.x[f_idx].copy()
    shift = physics.shift(ctx)
    for term in physics.position_sources():
        target = dt * term.divergence_source(ctx)[space.unknowns]
        moved = _displacement(step, geo, target, max(corr.rtol, term.source_rtol),
                              term.potential)  # fmt: skip
        shift = moved if shift is None else shift + moved
    if shift is None:
        shift = np.zeros_like(ps.x)
    else:
        shift[pred.spray] = 0.0
        _carry_fields(ps, scene, ctx, shift, np.where(fluid[:, None], ps.v, ub), corr.p_all)
    k_carried = energy.kinetic(m, ps.v[f_idx])
    books["carry"] = k_carried - energy.kinetic(m, corr.u_new)
    moves = dt * ps.v[f_idx] + shift[f_idx]
    lagrangian = not physics.fixed_frame
    if lagrangian:
        ps.x[f_idx] += moves
        books["potential.moves"] = energy.potential(m, dt * ps.v[f_idx], g)
        books["potential.shift"] = energy.potential(m, shift[f_idx], g)
    ps.x += ctx.wall_displacement
    solids = physics.place_solids(scene.solids, step.t + dt)
    keep_inside(ps, scene.walls, scene.dx, MIN_WALL_GAP * scene.dx, solids)
    if step.periodic is not None:
        wrap(ps.x, scene, step.periodic)
    _close_books(books, m, ps.v[f_idx], ps.x[f_idx], x_old, g, k_carried)
    _check_step(ps, scene, step.t, moves if lagrangian else np.zeros((0, ps.dim)))


def _book_works(books, m, u_old, u_new, u_star, accels, accel, f_idx, dt) -> None:
    """The terms', the scheme's and the pressure's works with the step's mean velocity
    (u^n + u^{n+1}) / 2: exactly K(u^{n+1}) - K(u^n) together, and a fluid at rest
    books none (the predictor's g dt that the projection removes is no work)."""
    u_mid = 0.5 * (u_old + u_new)
    for name, a in accels.items():
        books[f"work.{name}"] = dt * energy.power(m, u_mid, a[f_idx])
    terms = sum(books[f"work.{name}"] for name in accels)
    books["work.scheme"] = dt * energy.power(m, u_mid, accel) - terms
    books["pressure"] = energy.power(m, u_mid, u_new - u_star)


def _close_books(books: dict[str, float], m, v, x, x_old, g, k_carried: float) -> None:
    """What the wall clamp and the periodic wrap changed (K and P), E at the end and
    the residual of the books."""
    moved = books.get("potential.moves", 0.0) + books.get("potential.shift", 0.0)
    k_end = energy.kinetic(m, v)
    books["constraints"] = k_end - k_carried + energy.potential(m, x - x_old, g) - moved
    books["end"] = k_end + energy.potential(m, x, g)
    books["residual"] = books["end"] - books["start"] - sum(energy.entries(books).values())


def projection_form(scene: Scene, physics: Physics) -> str:
    """The scene's projection form, "incremental" or "standard" (its "auto" resolved
    from whether some term provides a body force and the scene has walls: asked of
    the terms, not of the scene's names, which have aliases)."""
    walled = bool(scene.walls or scene.solids)
    return scene.projection.projection_form(physics.provides("body_force"), walled)


def step_operators(
    ps: ParticleSet, scene: Scene, physics: Physics, t: float, dt: float, state: StepState
) -> tuple[StepContext, StepOperators, BoundaryData]:
    """The context, operators and boundary data (with the affine pressure part) of a
    step from (t, dt) at the present positions, as :func:`advance` builds them (sets
    the walls' velocities at t + dt and the free surface).  For diagnostics and tests
    of the projection."""
    return _prepare(_Step.of(ps, scene, physics, t, dt, state))


def _prepare(step: _Step) -> tuple[StepContext, StepOperators, BoundaryData]:
    """The step's context (neighbours, wall velocities, free surface), its operators
    (kept between steps by a fixed frame without a free surface) and the step's
    boundary data: the affine pressure part r, c_B and g_r (a value: the kept
    projection is never changed)."""
    ps, scene, physics, state = step.ps, step.scene, step.physics, step.state
    fluid, wall = ps.kind == FLUID, ps.kind == WALL
    static = physics.fixed_frame and not physics.free_surface
    kept = state.geometry if static else None
    with step.timer.stage("neighbours"):
        nl = kept.nl if kept is not None else _neighbours(ps, scene, step.periodic)
    ctx = StepContext.start(scene, ps, step.t, step.dt, nl)
    ctx.solids = physics.place_solids(scene.solids, step.t)
    physics.wall_velocity(ctx)
    surface = physics.surface(ctx)
    if surface is not None:
        ctx.surface_mask, ctx.surface_normals = surface.mask, surface.normals
        ps.extra["free_surface"] = surface.mask.astype(np.int8)
    unknown = fluid if ctx.surface_mask is None else fluid & ~ctx.surface_mask
    if kept is None:
        geo = _build_geometry(step, ctx, fluid, unknown)
        if static:
            state.geometry = geo
    else:
        geo = kept
    ctx.kgf, ctx.weights, ctx.space = geo.kgf, geo.weights, geo.space
    with step.timer.stage("assembly"):
        data = _boundary_data(step, ctx, geo, surface, wall)
    return ctx, geo, data


def _boundary_data(
    step: _Step, ctx: StepContext, geo: StepOperators, surface: Surface | None, wall: np.ndarray
) -> BoundaryData:
    """The affine pressure part r (walls' accelerations, the surface's pressures and
    stresses) and the projection's boundary data c_B, g_r of the step."""
    ps, scene, physics, nl = step.ps, step.scene, step.physics, ctx.nl
    body = physics.body_force(ps.dim)
    acc_b = np.where(wall[:, None], body[None, :] - ctx.wall_acceleration, 0.0)
    p_surface = None
    if surface is not None:
        level = surface_pressure(surface.level_normals, surface.distance, scene.rho0, body)
        p_surface = np.where(surface.mask, level, 0.0)
        stress = physics.surface_stress(ctx)
        if stress is not None:
            p_surface += stress
    r = geo.space.affine(acc_b, scene.rho0, p_surface)
    data = geo.projection.boundary_data(nl, geo.weights, ps.v, r, ctx.surface_mask)
    outflow = physics.outflow_rows(ps)
    for group in geo.groups:
        data = compatible_boundary_flux(geo.projection, nl, geo.weights, group, data, outflow)
    return data


def ghost_field(ps: ParticleSet, scene: Scene, physics: Physics, t: float = 0.0) -> np.ndarray:
    """The velocity of every particle, wall particles carrying their no-slip ghost
    velocities (:func:`isph.flow.walls.ghost_velocities`) at the present positions (the
    time `t`, for moving solids): the smooth field through the wall faces that probes
    and centrelines interpolate."""
    nl = _neighbours(ps, scene, _periodic(physics, scene))
    fluid, wall = ps.kind == FLUID, ps.kind == WALL
    space = _pressure_space(nl, ps, scene, physics, fluid, fluid,
                            physics.place_solids(scene.solids, t))  # fmt: skip
    return ghost_velocities(ps.v, space.ghost, space.wall_weight, wall, space.slip)


def _pressure_space(
    nl, ps, scene: Scene, physics: Physics, fluid, unknown, solids
) -> PressureSpace:
    """The step's pressure space, with the wall particles' mirror points and the
    free-slip walls' reflections for the ghost velocities (none for the open
    boundaries' buffers, whose velocities are data)."""
    mirrors = mirror_offsets(ps, scene.walls, scene.dx, solids)
    slip = slip_reflections(ps, scene.walls, scene.free_slip, scene.dx, solids)
    return pressure_space(nl, fluid, unknown, ps.kind == WALL, h=scene.h,
                          mirror_offsets=mirrors, slip=slip, data_rows=physics.buffer_rows(ps),
                          pressure_data=physics.pressure_rows(ps))  # fmt: skip


def _neighbours(ps: ParticleSet, scene: Scene, periodic) -> NeighbourList:
    """The step's neighbour list: wall-wall pairs left out (no operator reads them:
    every step bitwise the same without them, ``tests/test_neighbours.py``)."""
    return find_neighbours(
        ps.x, scene.h, support=get_kernel(scene.kernel).support, periodic=periodic,
        box=(scene.lo, scene.hi) if periodic is not None else None, apart=ps.kind == WALL,
    )  # fmt: skip


def _build_geometry(step: _Step, ctx: StepContext, fluid, unknown) -> StepOperators:
    """Pair weights, pressure space, projection (K) and closed groups at x^n."""
    ps, scene, state, timer, nl = step.ps, step.scene, step.state, step.timer, ctx.nl
    V = ps.volume
    with timer.stage("operators"):
        kgf = ctx.kernel_gradient()
        if state.zero_sums is None:
            state.zero_sums = ZeroSumSolver()
        weights = pair_weights(scene.projection.weights, nl, kgf, V, fluid, unknown,
                               state.zero_sums)  # fmt: skip
        space = _pressure_space(nl, ps, scene, step.physics, fluid, unknown, ctx.solids)
    with timer.stage("assembly"):
        eps = scene.projection.theta(ctx.surface_mask is not None)
        operator = scene.projection.operator
        # the matrix-free K is preconditioned from S, whatever its share of K
        need_s = eps > 0 or operator == "matrix_free"
        S = compact_laplacian(nl, kgf, V, unknown, fluid) if need_s else None
        proj = build_projection(nl, weights, space, fluid, V, eps, S, operator)
        groups = floating_groups(proj.K)
    return StepOperators(nl, kgf, weights, space, proj, groups)


def _rtol(scene: Scene, state: StepState, nl: NeighbourList, p: np.ndarray, unknowns) -> float:
    """The scene's rtol, its "auto" resolved from the last pressure (kept ``reuse_steps``)."""
    s = scene.solver
    if s.rtol != AUTO:
        return float(s.rtol)
    state.tolerance.max_age = s.reuse_steps
    extent = float((scene.hi - scene.lo).max())
    return state.tolerance.get(
        lambda: step_rtol(nl, p, unknowns, h=scene.h, kernel=scene.kernel, extent=extent)
    )


def _solve(
    step: _Step, geo: StepOperators, b: np.ndarray, rtol: float, x0: np.ndarray | None = None
) -> SolveResult:
    """K dp = b on the scene's backend, the closed groups pinned (one solve), through
    the scene's fallback chain.

    With scipy the preconditioner comes from the step state's cache (rebuilt every
    ``reuse_steps`` steps); PETSc builds its own from the name in every solve (the
    cache hands the name back).  An unconverged result (every link failed) is
    returned as it is: the driver's retry is the last resort.
    """
    scene, state, timer, space = step.scene, step.state, step.timer, geo.space
    s = scene.solver
    if b.size == 0:  # every fluid particle on the free surface (spray): nothing to solve
        return SolveResult(
            np.zeros(0),
            True,
            0,
            0.0,
            np.zeros(1),
            s.method,
            s.preconditioner,
            "no pressure unknowns: every fluid particle is on the free surface",
        )
    with timer.stage("assembly"):
        K, b = pin(geo.projection.K, b, geo.groups)
        reuse = state.preconditioner
        reuse.max_age = s.reuse_steps
        M, _ = reuse.get(K.approximation(), s.preconditioner,
                         state.particle_ids(space.unknowns), backend=s.backend)  # fmt: skip
    opts = s.options(rtol)
    with timer.stage("solve"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        run = solve if opts.fallback is None else opts.fallback.solve
        res = run(K, b, preconditioner=M, x0=x0, **opts.krylov())
    return res


def _displacement(
    step: _Step, geo: StepOperators, target: np.ndarray, rtol: float, potential: ParticleMemory
) -> np.ndarray:
    """The particle displacement dx = V^-1 C^T psi, K psi = `target`, whose tested
    divergence C dx is the target's (exactly where K = Q): a move of the particles
    alone, not of their velocities.  Solved with the pressure solve's matrix and
    preconditioner to `rtol` from the last psi the source term keeps (`potential`,
    by the run's particle index), which takes this one; returns (n, d), zero off
    the fluid."""
    proj, space = geo.projection, geo.space
    ids = step.state.particle_ids(space.unknowns)
    res = _solve(step, geo, _compatible(target, geo.groups), rtol, potential.get(ids))
    potential.set(ids, res.x)
    out = np.zeros((space.n_particles, proj.dim))
    out[proj.fluid] = -proj.gradient(res.x)
    return out


def _on_unknowns(kept: np.ndarray | None, space: PressureSpace) -> np.ndarray | None:
    """A kept per-particle solution on this step's unknowns (a warm start), None when
    there is none or it belongs to another particle set."""
    if kept is None or kept.shape[0] != space.n_particles:
        return None
    return kept[space.unknowns]


def _on_particles(x: np.ndarray, space: PressureSpace) -> np.ndarray:
    """A solution on the unknowns spread to every particle (zero elsewhere), to keep."""
    out = np.zeros(space.n_particles)
    out[space.unknowns] = x
    return out


def _compatible(source: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """A divergence source with zero sum over every closed group (the only part the
    closed pressure equation can satisfy; the rest would go into the pin)."""
    out = source.copy()
    for group in groups:
        out[group] -= source[group].mean()
    return out


def _carry_fields(ps, scene, ctx, shift, v_all, p_all) -> None:
    """Velocity and pressure carried along with the shift dr to first order,
    phi(x + dr) = phi + dr . grad phi, the velocity limited to its range over the
    particle's neighbours (in place).

    The gradient (``scene.projection.carry``): "least_squares", the quadratic
    least-squares fit (second order; wall particles carry their ghost velocity,
    the smooth extension), or "pairs", the pair weights' difference gradient.
    "auto" takes the fit without a free surface (the pair gradient is first order
    and dissipates a vortex far faster than its viscosity) and the pair gradient
    with one (near a free surface the fit's velocity gradient amplifies the
    particle noise until the flow breaks down); ``docs/projection.md`` has the
    measurements.

    The velocity's carry is limited: each component clipped to [min_j u_j, max_j u_j]
    over the support (the particle and the ghost velocities the gradient is taken of
    included; the bound of Barth & Jespersen 1989, AIAA 89-0366), an interpolation
    that cannot create a new extremum.  Unlimited, the carry of a particle sliding
    against a wall extrapolates across the unresolved wall layer and feeds its own
    velocity (cavity Re 3200, nx 25: a particle under the lid sped up by 4 % a step
    to 3.8 U).  A smooth field's carry is within the range (dr is a fraction of the
    spacing), so the limit acts only where the field is not resolved.  The pressure
    is carried unlimited: clipping it moved the dam-break front (relative RMS 6.2 %
    -> 6.8 %) and no instability was seen to come from it.
    """
    fluid, nl = ps.kind == FLUID, ctx.nl
    if scene.projection.carry_gradient(ctx.surface_mask is not None) == "least_squares":
        w, bad = ctx.least_squares()
        w = w[:, : ps.dim]
        v_field = ctx.mirrored(v_all)
        grad_u = apply_weights(nl, w, v_field)  # (n, d, d): d u_b / d x_a
        grad_p = apply_weights(nl, w, p_all)
    else:
        bad = np.zeros(ps.n, dtype=np.bool_)
        v_field = v_all
        grad_u = difference_gradient(nl, ctx.weights, v_all, ps.volume)
        grad_p = difference_gradient(nl, ctx.weights, p_all, ps.volume)
    ok = fluid & ~bad
    v_lo, v_hi = neighbour_range(nl, v_field)
    v = ps.v[ok] + np.einsum("ia,iab->ib", shift[ok], grad_u[ok])
    ps.v[ok] = np.clip(v, v_lo[ok], v_hi[ok])
    ps.p[ok] += np.einsum("ia,ia->i", shift[ok], grad_p[ok])


def _check_step(ps: ParticleSet, scene: Scene, t: float, moves: np.ndarray) -> None:
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} after the step at t = {t:.6g}")
    jump = float(np.linalg.norm(moves, axis=1).max()) if moves.size else 0.0
    if jump > scene.h:
        raise SolverBreakdownError(
            f"a fluid particle moved {jump / scene.dx:.3g} dx in the step at t = {t:.6g} "
            "(more than h): the run has blown up"
        )


def spray_particles(ctx: StepContext) -> np.ndarray:
    """(n,) bool: the spray, free-surface fluid particles with fewer than
    ``MIN_NEIGHBOURS`` partners (fluid or wall) in their support.

    Too few partners carry no pressure gradient worth the name (their moments are
    the identity), and the few pairs they have kicked droplets off the dam break's
    jet at up to 11.8 m/s, 3 L above the height their energy allowed.  A spray
    particle moves ballistically: u^{n+1} = u^n + dt g (the body force alone, no
    other term, no pressure, no shift), x^{n+1} = x^n + dt u^{n+1}, so it keeps its
    energy at detachment (symplectic Euler loses g^2 dt^2 / 2 a step) and can rise
    no higher than it allows; it rejoins the pressure space once it has the
    partners again (landing).  None without a free surface.
    """
    if ctx.surface_mask is None:
        return np.zeros(ctx.particles.n, dtype=bool)
    partners = ctx.nl.counts() - 1
    return ctx.surface_mask & ctx.fluid & (partners < MIN_NEIGHBOURS[ctx.dim])


def _ballistic(
    accels: dict[str, np.ndarray], spray: np.ndarray, body_forces: list[str], g: np.ndarray
) -> dict[str, np.ndarray]:
    """The terms' accelerations with the spray's zero, but g for the (first) body force
    (the well-balanced M1 g of a truncated support is not what a droplet feels)."""
    if not spray.any():
        return accels
    on = spray[:, None]
    out = {k: np.where(on, 0.0, a) for k, a in accels.items()}
    if body_forces:
        out[body_forces[0]] = np.where(on, g, accels[body_forces[0]])
    return out


def _periodic(physics: Physics, scene: Scene) -> np.ndarray | None:
    mask = physics.periodic_axes(scene.dim)
    return mask if mask.any() else None


def wrap(x: np.ndarray, scene: Scene, periodic: np.ndarray) -> None:
    """Wrap positions into the domain box along the periodic axes (in place)."""
    lo, hi = scene.lo, scene.hi
    for a in np.flatnonzero(periodic):
        length = hi[a] - lo[a]
        x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], length)
        x[x[:, a] >= hi[a], a] = lo[a]  # round-off of mod at the top face
