"""One projection step of incompressible SPH (Chorin 1968; Cummins & Rudman 1999).

Per step, as in Lind et al. (2012), J. Comput. Phys. 231:1499:

0. the fluid particles are advected to x* = x^n + dt u^n, where the pressure
   of this step is computed (so it answers the advection of this step);
1. neighbours of every particle (fluid, wall, dummy) at x*;
2. wall velocities at t^{n+1} (moving walls) and free-surface particles, if
   the scene names those effects;
3. the active set: fluid particles and the wall particles with a fluid
   neighbour; the scheme's operators on it (Laplacian, gradient, wall rows);
4. predictor u* = u^n + dt a(u^n), a the sum of the named non-pressure terms;
   at wall particles u*_w = u_w^n + dt a_w, the extension the wall condition
   needs;
5. pressure Poisson equation, warm-started from p^n,
       Lap p = (rho / dt) div u* [+ (L - D G) p^n]      (fluid)
       n . grad p = rho n . (a_w - a_wall)              (walls, Neumann)
       p + delta n . grad p = 0                         (free surface)
   The bracket (``solver.projection = "incremental"``, the default) is a
   defect correction on interior rows that makes the step converge to the
   projection the velocity correction applies (see _defect_correction);
   ``"standard"`` is Chorin's projection.  Enclosed domains are gauged (zero
   mean), never noised;
6. correction u^{n+1} = u* - (dt / rho) grad p on fluid particles;
7. shifting (if named), carrying u and p along to first order;
8. advection x^{n+1} = x^n + dt (u^n + u^{n+1}) / 2 (+ shift), periodic wrap;
   fluid particles stay at least dx/4 from wall faces (:mod:`isph.walls`).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .errors import SolverBreakdownError
from .kernels import get_kernel
from .neighbours import NeighbourList, find_neighbours
from .operators import apply_weights, divergence, gradient, kernel_sums
from .particles import DUMMY, FLUID, WALL, ParticleSet
from .physics import Physics
from .poisson import LAPLACIANS, ConvergenceWarning
from .poisson.boundary import ROW_DIRICHLET, ROW_NEUMANN, ROW_ROBIN
from .poisson.problem import solve_on_neighbours
from .scene import Scene
from .step_rows import ActiveSet, active_set, defect_correction
from .walls import keep_inside

__all__ = ["StepContext", "StepRecord", "advance", "time_step"]

#: closest approach of a fluid particle to a wall face, in dx (the initial gap is 1/2)
MIN_WALL_GAP = 0.25
#: steps a Lagrangian run reuses its pressure preconditioner (fixed frames: always)
REBUILD_EVERY = 10


@dataclass
class StepRecord:
    """What one step did and cost."""

    t: float
    dt: float
    iterations: int
    residual: float
    converged: bool
    max_div: float
    kinetic_energy: float
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class StepContext:
    """What the physics terms of one step see.

    Full-set data (every particle): `particles`, `full_nl`, wall motion arrays,
    free-surface rows.  Active-set data (fluid + wall particles touching
    fluid): `idx` (their indices), `nl`, `lap`, `grad`, `u` (velocity at t^n).
    """

    scene: Scene
    particles: ParticleSet
    t: float
    dt: float
    full_nl: NeighbourList
    wall_acceleration: np.ndarray
    wall_displacement: np.ndarray
    idx: np.ndarray | None = None
    nl: NeighbourList | None = None
    lap: np.ndarray | None = None
    grad: np.ndarray | None = None
    u: np.ndarray | None = None
    surface_mask: np.ndarray | None = None
    surface_normals: np.ndarray | None = None
    _sums: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def n(self) -> int:
        """Particles in the active set."""
        return self.nl.n

    @property
    def dim(self) -> int:
        return self.particles.dim

    @property
    def fluid_rows(self) -> np.ndarray:
        """Fluid particles among the active set."""
        return self.particles.kind[self.idx] == FLUID

    def kernel_sums(self) -> tuple[np.ndarray, np.ndarray]:
        """(grad C, div r) of every particle over fluid and dummy particles (cached)."""
        if self._sums is None:
            ps = self.particles
            contributes = (ps.kind == FLUID) | (ps.kind == DUMMY)
            self._sums = kernel_sums(self.full_nl, ps.volume, self.scene.kernel, contributes)
        return self._sums

    def near_surface(self) -> np.ndarray:
        """Particles with a free-surface particle inside their support."""
        nl = self.full_nl
        hit = apply_weights(nl, np.ones(nl.nnz), self.surface_mask.astype(float))
        return hit > 0


def time_step(ps: ParticleSet, scene: Scene, physics: Physics) -> float:
    """dt = min(cfl h / max|u|, the terms' limits (viscous, body force), dt_max)."""
    moving = (ps.kind == FLUID) | (ps.kind == WALL)
    speed = float(np.sqrt((ps.v[moving] ** 2).sum(axis=1).max())) if moving.any() else 0.0
    dt = scene.time.dt_max
    if speed > 0:
        dt = min(dt, scene.time.cfl * scene.h / speed)
    for term in physics.hooks["dt_limit"]:
        dt = min(dt, term.dt_limit(scene, ps))
    if not np.isfinite(dt):
        raise SolverBreakdownError(
            "no time-step limit: the fluid is at rest and no term limits dt; set scene.time.dt_max"
        )
    return dt


def advance(
    ps: ParticleSet, scene: Scene, physics: Physics, t: float, dt: float, cache: dict
) -> StepRecord:
    """Advance the particles by one projection step (in place); see the module docstring.

    `cache` carries warm starts between steps (and, in a fixed frame, the
    neighbours and operators, which then never change).
    """
    timings = {"neighbours": 0.0, "assembly": 0.0, "solve": 0.0}
    t_start = time.perf_counter()
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} before the step at t = {t:.6g}")
    periodic = _periodic(physics, scene)
    fluid = ps.fluid
    lagrangian = not physics.hooks["fixed_frame"]
    x_n = ps.x[fluid].copy()
    if lagrangian:
        _advect_to_pressure_positions(ps, scene, dt, periodic)
    geo = _geometry(ps, scene, physics, t, dt, periodic, cache, timings)
    ctx, act, ops = geo.ctx, geo.act, geo.ops
    nl, idx, fluid_a = act.nl, act.idx, act.fluid

    # --- predictor ------------------------------------------------------------------
    rho = scene.rho0
    u_n = ps.v[idx].copy()
    u_n[act.wall] = geo.u_wall_old[idx][act.wall]
    ctx.u = u_n
    accel = np.zeros_like(u_n)
    wall_accel = np.zeros_like(u_n)  # what the wall pressure condition balances
    for term in physics.hooks["acceleration"]:
        a = term.acceleration(ctx)
        accel += a
        if term.AT_WALLS:
            wall_accel += a
    if scene.time.scheme == "ab2":
        accel = _adams_bashforth(accel, idx, fluid_a, ps.n, dt, cache)
    u_star = u_n + dt * accel

    # --- pressure --------------------------------------------------------------------
    res = _pressure(ps, scene, physics, ctx, act, ops, u_star, wall_accel, dt, cache)
    timings["assembly"] += res.timings["assembly"]
    timings["solve"] = res.timings["solve"] + res.timings["preconditioner"]
    p = res.u

    # --- correction, shifting, advection ------------------------------------------------
    u_new = u_star - dt / rho * gradient(nl, ctx.grad, p)
    u_check = np.where(fluid_a[:, None], u_new, ps.v[idx])  # walls hold u_w^{n+1}
    div_after = divergence(nl, ctx.grad, u_check)[fluid_a]
    fluid_idx = idx[fluid_a]
    # diagnostics written with the frames (ParticleSet.extra)
    ps.extra["divergence"] = np.zeros(ps.n)
    ps.extra["divergence"][fluid_idx] = div_after
    ps.p[:] = 0.0
    ps.p[idx] = p
    ps.v[fluid_idx] = u_new[fluid_a]
    step = dt * 0.5 * (u_n[fluid_a] + u_new[fluid_a])
    shift = np.zeros_like(ps.x)
    for term in physics.hooks["shift"]:
        shift += term.shift(ctx)
    if physics.hooks["shift"]:
        dr = shift[idx]
        grad_u = apply_weights(nl, ctx.grad, u_check)  # (n_a, d, d): d u_b / d x_a
        ps.v[fluid_idx] += np.einsum("ia,iab->ib", dr, grad_u)[fluid_a]
        ps.p[idx] += np.einsum("ia,ia->i", dr, gradient(nl, ctx.grad, p))
    ps.x[fluid] = x_n
    if lagrangian:
        ps.x[fluid_idx] += step + shift[fluid_idx]
    ps.x += ctx.wall_displacement
    keep_inside(ps, scene.walls, MIN_WALL_GAP * scene.dx)
    if periodic is not None:
        _wrap(ps.x, scene, periodic)
    _check_step(ps, scene, t, step + shift[fluid_idx])
    vf = ps.v[ps.fluid]
    timings["rest"] = time.perf_counter() - t_start - sum(timings.values())
    return StepRecord(
        t=t + dt,
        dt=dt,
        iterations=res.iterations,
        residual=res.residual_norm,
        converged=res.converged,
        max_div=float(np.abs(div_after).max()) if div_after.size else 0.0,
        kinetic_energy=float(0.5 * (ps.m[ps.fluid] * (vf**2).sum(axis=1)).sum()),
        timings=timings,
    )


def _advect_to_pressure_positions(ps: ParticleSet, scene: Scene, dt: float, periodic) -> None:
    """x* = x^n + dt u^n: this step's pressure answers this step's advection."""
    fluid = ps.fluid
    ps.x[fluid] += dt * ps.v[fluid]
    if periodic is not None:
        _wrap(ps.x, scene, periodic)
    v_keep = ps.v.copy()
    keep_inside(ps, scene.walls, MIN_WALL_GAP * scene.dx)
    ps.v[:] = v_keep  # at x* only positions are held back


@dataclass
class _Geometry:
    ctx: StepContext
    act: ActiveSet
    ops: object
    u_wall_old: np.ndarray


def _geometry(ps, scene, physics, t, dt, periodic, cache, timings) -> _Geometry:
    """Neighbours, wall motion, free surface, active set and operators of the step.

    In a fixed frame without a free surface all but the wall motion are the same
    every step, so they are computed once and kept in `cache`.
    """
    u_wall_old = ps.v.copy()
    static = bool(physics.hooks["fixed_frame"]) and not physics.hooks["surface"]
    kept = cache.get("geometry") if static else None
    if kept is not None and kept[0].n == ps.n:
        full_nl, act, ops = kept
    else:
        t0 = time.perf_counter()
        full_nl = find_neighbours(
            ps.x, scene.h, support=get_kernel(scene.kernel).support, periodic=periodic,
            box=(scene.lo, scene.hi) if periodic is not None else None,
        )  # fmt: skip
        timings["neighbours"] = time.perf_counter() - t0
        act = ops = None
    ctx = StepContext(scene, ps, t, dt, full_nl, np.zeros_like(ps.v), np.zeros_like(ps.v))
    for term in physics.hooks["wall_velocity"]:
        term.wall_velocity(ctx)
    surface = None
    for term in physics.hooks["surface"]:
        surface = term.surface(ctx)
        ctx.surface_mask, ctx.surface_normals = surface[0], surface[1]
        ps.extra["free_surface"] = surface[0].astype(np.int8)
    t0 = time.perf_counter()
    if act is None:
        act = active_set(ps, full_nl, scene.dx, surface)
        ops = LAPLACIANS.get(scene.solver.laplacian).build(
            act.nl, ps.volume[act.idx], None, get_kernel(scene.kernel), act.bc,
            with_gradient=True, strict=False,
        )  # fmt: skip
        # rows that cannot carry the operators (isolated particles)
        act.bc.kind[ops.degenerate] = ROW_DIRICHLET
        if static:
            cache["geometry"] = (full_nl, act, ops)
    ctx.nl, ctx.idx, ctx.lap, ctx.grad = act.nl, act.idx, ops.data, ops.gradient
    timings["assembly"] = time.perf_counter() - t0
    return _Geometry(ctx, act, ops, u_wall_old)


def _pressure(ps, scene, physics, ctx, act, ops, u_star, wall_accel, dt, cache):
    """Fill the rows' values and solve the pressure equation (warm-started from p^n)."""
    rho, s = scene.rho0, scene.solver
    nl, bc = act.nl, act.bc
    f = rho / dt * divergence(nl, ctx.grad, u_star)
    p_old = ps.p[act.idx]
    if s.projection == "incremental":
        f += defect_correction(nl, ctx.lap, ctx.grad, p_old, bc.kind)
    a_wall = ctx.wall_acceleration[act.idx]
    wall_rows = bc.kind == ROW_NEUMANN
    bc.values[wall_rows] = rho * np.einsum(
        "ia,ia->i", bc.normals[wall_rows], wall_accel[wall_rows] - a_wall[wall_rows]
    )
    bc.values[bc.kind == ROW_ROBIN] = 0.0
    fixed = bc.kind == ROW_DIRICHLET  # isolated fluid: p = 0; walls: p^n
    bc.values[fixed] = np.where(act.fluid[fixed], 0.0, p_old[fixed])
    reuse = cache.setdefault(
        "solver", {"max_age": 10**9 if physics.hooks["fixed_frame"] else REBUILD_EVERY}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = solve_on_neighbours(
            nl, f, volume=ps.volume[act.idx], bc=bc, laplacian=s.laplacian, kernel=scene.kernel,
            method=s.method, preconditioner=s.preconditioner, rtol=s.rtol, maxiter=s.maxiter,
            x0=p_old, ops=ops, aux_x0=cache.get("gauge"),
            reuse=reuse,
        )  # fmt: skip
    if res.auxiliary is not None:
        cache["gauge"] = res.auxiliary
    return res


def _check_step(ps: ParticleSet, scene: Scene, t: float, moves: np.ndarray) -> None:
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} after the step at t = {t:.6g}")
    jump = float(np.abs(moves).max()) if moves.size else 0.0
    if jump > scene.h:
        raise SolverBreakdownError(
            f"a fluid particle moved {jump / scene.dx:.3g} dx in the step at t = {t:.6g} "
            "(more than h): the run has blown up"
        )


def _adams_bashforth(accel, idx, fluid_a, n, dt, cache) -> np.ndarray:
    """Second-order Adams-Bashforth extrapolation of the fluid accelerations.

    a* = a^n + (dt / (2 dt_old)) (a^n - a^{n-1}) (variable-step AB2).  Forward
    Euler on the explicit convective and viscous terms carries a numerical
    viscosity -|u|^2 dt / 2 (it made a cavity vortex ~10 % too strong at
    CFL 0.1); AB2 removes it to third order.  The previous accelerations are
    kept per particle (cache), so walls joining or leaving the active set do
    not matter; the first step is Euler.
    """
    full = np.zeros((n, accel.shape[1]))
    full[idx[fluid_a]] = accel[fluid_a]
    old, dt_old = cache.get("accel"), cache.get("accel_dt")
    cache["accel"], cache["accel_dt"] = full, dt
    if old is None or old.shape != full.shape:
        return accel
    out = accel.copy()
    k = idx[fluid_a]
    out[fluid_a] += dt / (2.0 * dt_old) * (accel[fluid_a] - old[k])
    return out


def _periodic(physics: Physics, scene: Scene) -> np.ndarray | None:
    mask = physics.periodic_axes(scene.dim)
    return mask if mask.any() else None


def _wrap(x: np.ndarray, scene: Scene, periodic: np.ndarray) -> None:
    lo, hi = scene.lo, scene.hi
    for a in np.flatnonzero(periodic):
        length = hi[a] - lo[a]
        x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], length)
        x[x[:, a] >= hi[a], a] = lo[a]  # round-off of mod at the top face
