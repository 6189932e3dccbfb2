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
from .poisson.boundary import (
    ROW_DIRICHLET,
    ROW_LAPLACIAN,
    ROW_NEUMANN,
    ROW_ROBIN,
    BoundaryConditions,
)
from .poisson.problem import solve_on_neighbours
from .scene import Scene
from .walls import keep_inside

__all__ = ["StepContext", "StepRecord", "advance", "time_step"]

#: closest approach of a fluid particle to a wall face, in dx (the initial gap is 1/2)
MIN_WALL_GAP = 0.25
#: a wall particle joins the pressure equation with bulk (non-surface) fluid closer
#: than this, in dx: the fluid layer next to it, not the surface particles beside
#: it (a wall particle level with a free surface coupled with the surface rows
#: into a growing corner oscillation)
WALL_REACH = 1.05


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

    `cache` carries warm starts between steps.
    """
    timings = {"neighbours": 0.0, "assembly": 0.0, "solve": 0.0}
    t_start = time.perf_counter()
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} before the step at t = {t:.6g}")
    kernel = get_kernel(scene.kernel)
    periodic = _periodic(physics, scene)
    fluid = ps.fluid
    lagrangian = not physics.hooks["fixed_frame"]
    x_n = ps.x[fluid].copy()
    if lagrangian:
        ps.x[fluid] += dt * ps.v[fluid]  # x*: this step's pressure answers this step's advection
    if periodic is not None:
        _wrap(ps.x, scene, periodic)
    v_keep = ps.v.copy()
    keep_inside(ps, scene.walls, MIN_WALL_GAP * scene.dx)
    ps.v[:] = v_keep  # at x* only positions are held back
    t0 = time.perf_counter()
    full_nl = find_neighbours(
        ps.x, scene.h, support=kernel.support, periodic=periodic,
        box=(scene.lo, scene.hi) if periodic is not None else None,
    )  # fmt: skip
    timings["neighbours"] = time.perf_counter() - t0
    ctx = StepContext(scene, ps, t, dt, full_nl, np.zeros_like(ps.v), np.zeros_like(ps.v))
    walls = ps.kind == WALL
    u_wall_old = ps.v[walls].copy()
    for term in physics.hooks["wall_velocity"]:
        term.wall_velocity(ctx)
    for term in physics.hooks["surface"]:
        ctx.surface_mask, ctx.surface_normals, surface_distance = term.surface(ctx)

    # --- the active set and its operators ------------------------------------------
    t0 = time.perf_counter()
    # a wall particle takes part if bulk fluid (not free-surface fluid) lies within
    # WALL_REACH dx: wall particles beside or above a free surface stand in air
    bulk = ps.fluid if ctx.surface_mask is None else ps.fluid & ~ctx.surface_mask
    reach = WALL_REACH * scene.dx
    touching = walls & _near(full_nl, ps.fluid, reach)
    # walls touched only by free-surface fluid (beside a waterline, under a toe) take
    # part in the flow (no-slip, stencils) but copy the pressure of that fluid
    copying = touching & ~_near(full_nl, bulk, reach)
    active = ps.fluid | touching
    if ctx.surface_mask is not None and walls.any():
        _tangent_to_walls(full_nl, ctx.surface_normals, ctx.surface_mask, ps, active, scene.dx)
    nl, idx = full_nl.subset(active)
    ctx.nl, ctx.idx = nl, idx
    kind = ps.kind[idx]
    fluid_a, wall_a = kind == FLUID, kind == WALL
    rows = np.zeros(nl.n, dtype=np.int8)
    rows[wall_a] = ROW_NEUMANN
    distance = np.zeros(nl.n)
    normals = ps.normal[idx].copy()
    if ctx.surface_mask is not None:
        surf = ctx.surface_mask[idx]
        rows[surf] = ROW_ROBIN
        normals[surf] = ctx.surface_normals[idx][surf]
        distance[surf] = surface_distance[idx][surf]
    bc = BoundaryConditions(rows, np.zeros(nl.n), normals, distance)
    V = ps.volume[idx]
    ops = LAPLACIANS.get(scene.solver.laplacian).build(
        nl, V, None, kernel, bc, with_gradient=True, strict=False
    )
    degenerate = ops.degenerate if ops.degenerate is not None else np.zeros(nl.n, dtype=bool)
    bc.kind[degenerate] = ROW_DIRICHLET  # isolated particles: p = 0 (fluid), p^n (walls)
    ctx.lap, ctx.grad = ops.data, ops.gradient
    timings["assembly"] = time.perf_counter() - t0

    # --- predictor ------------------------------------------------------------------
    rho = scene.rho0
    u_n = ps.v[idx].copy()
    u_n[wall_a] = _old_wall_velocity(ps, walls, u_wall_old)[idx][wall_a]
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
    f = rho / dt * divergence(nl, ctx.grad, u_star)
    p_old = ps.p[idx]
    if scene.solver.projection == "incremental":
        f += _defect_correction(nl, ctx, p_old, bc)
    a_wall = ctx.wall_acceleration[idx]
    wall_rows = bc.kind == ROW_NEUMANN
    bc.values[wall_rows] = rho * np.einsum(
        "ia,ia->i", normals[wall_rows], wall_accel[wall_rows] - a_wall[wall_rows]
    )
    bc.values[bc.kind == ROW_ROBIN] = 0.0
    bc.values[degenerate] = np.where(fluid_a[degenerate], 0.0, p_old[degenerate])
    s = scene.solver
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = solve_on_neighbours(
            nl, f, volume=V, bc=bc, laplacian=s.laplacian, kernel=scene.kernel,
            method=s.method, preconditioner=s.preconditioner, rtol=s.rtol, maxiter=s.maxiter,
            x0=p_old, ops=ops, aux_x0=cache.get("gauge"),
            replace_rows=_copy_rows(nl, copying[idx], fluid_a, reach),
        )  # fmt: skip
    if res.auxiliary is not None:
        cache["gauge"] = res.auxiliary
    timings["assembly"] += res.timings["assembly"]
    timings["solve"] = res.timings["solve"] + res.timings["preconditioner"]
    p = res.u

    # --- correction, shifting, advection ------------------------------------------------
    u_new = u_star - dt / rho * gradient(nl, ctx.grad, p)
    u_check = np.where(fluid_a[:, None], u_new, ps.v[idx])  # walls hold u_w^{n+1}
    div_after = divergence(nl, ctx.grad, u_check)[fluid_a]
    fluid_idx = idx[fluid_a]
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
    bad = ps.check_finite()
    if bad is not None:
        raise SolverBreakdownError(f"non-finite {bad} after the step at t = {t:.6g}")
    jump = float(np.abs(step + shift[fluid_idx]).max()) if fluid_idx.size else 0.0
    if jump > scene.h:
        raise SolverBreakdownError(
            f"a fluid particle moved {jump / scene.dx:.3g} dx in the step at t = {t:.6g} "
            "(more than h): the run has blown up"
        )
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


def _defect_correction(nl, ctx, p_old: np.ndarray, bc: BoundaryConditions) -> np.ndarray:
    """(L - D G) p^n on interior Laplacian rows: the defect of the compact Laplacian
    L against the divergence of the gradient D G that the correction applies.

    Added to the right-hand side it makes the step converge to the projection
    D G p = (rho/dt) D u* the velocity correction actually uses, so a smooth
    divergence-free field is not projected again every step (no spurious
    dissipation; Goda 1979's incremental idea as a defect correction).  Rows
    next to a wall, free-surface or isolated particle are left out: their
    one-sided stencils would feed the defect of the boundary rows back.
    """
    lap_p = apply_weights(nl, ctx.lap, p_old)
    dg_p = divergence(nl, ctx.grad, gradient(nl, ctx.grad, p_old))
    boundary = (bc.kind != ROW_LAPLACIAN).astype(float)
    interior = (bc.kind == ROW_LAPLACIAN) & (apply_weights(nl, np.ones(nl.nnz), boundary) == 0)
    return np.where(interior, lap_p - dg_p, 0.0)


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


def _copy_rows(nl: NeighbourList, copy: np.ndarray, fluid: np.ndarray, reach: float):
    """Rows p_w - mean(p of the fluid within reach) = 0 for the walls in `copy`."""
    if not copy.any():
        return None
    import scipy.sparse as sp

    w = np.where((nl.r < reach) & fluid[nl.indices], 1.0, 0.0)
    rows = np.repeat(np.arange(nl.n), np.diff(nl.indptr))
    total = np.bincount(rows, weights=w, minlength=nl.n)
    M = sp.csr_matrix(
        (-w / np.maximum(total[rows], 1.0), nl.indices, nl.indptr), shape=(nl.n, nl.n)
    )
    M = (M + sp.eye(nl.n, format="csr")).tocsr()
    sel = np.flatnonzero(copy)
    return sel, M[sel], np.zeros(sel.size)


def _near(nl: NeighbourList, mask: np.ndarray, radius: float) -> np.ndarray:
    """Particles with a particle of `mask` closer than `radius`."""
    close = np.where(nl.r < radius, 1.0, 0.0)
    return apply_weights(nl, close, mask.astype(float)) > 0


def _tangent_to_walls(nl, normals, surface, ps, active, dx) -> None:
    """A free surface meets a wall at right angles: drop the wall-normal part of
    the surface normal next to a wall (the dummies beyond the wall tilt grad C)."""
    close = np.where(nl.r < 1.5 * dx, 1.0, 0.0)
    wall_normal = apply_weights(nl, close, ps.normal * (active & (ps.kind == WALL))[:, None])
    near = surface & (np.linalg.norm(wall_normal, axis=1) > 0)
    if not near.any():
        return
    nw = wall_normal[near] / np.linalg.norm(wall_normal[near], axis=1)[:, None]
    n = normals[near] - np.einsum("ia,ia->i", normals[near], nw)[:, None] * nw
    size = np.linalg.norm(n, axis=1)
    ok = size > 1e-6
    n[ok] /= size[ok, None]
    n[~ok] = normals[near][~ok]
    normals[near] = n


def _old_wall_velocity(ps: ParticleSet, walls: np.ndarray, old: np.ndarray) -> np.ndarray:
    v = ps.v.copy()
    v[walls] = old
    return v


def _periodic(physics: Physics, scene: Scene) -> np.ndarray | None:
    mask = physics.periodic_axes(scene.dim)
    return mask if mask.any() else None


def _wrap(x: np.ndarray, scene: Scene, periodic: np.ndarray) -> None:
    lo, hi = scene.lo, scene.hi
    for a in np.flatnonzero(periodic):
        length = hi[a] - lo[a]
        x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], length)
        x[x[:, a] >= hi[a], a] = lo[a]  # round-off of mod at the top face
