"""The time loop: particles from a scene, adaptive dt, steps, records, observers."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from .geometry import box_walls, lattice
from .particles import DUMMY, FLUID, WALL, ParticleSet
from .physics import Physics
from .projection import StepRecord, advance, time_step
from .scene import Scene

__all__ = ["Simulation", "build_particles"]

#: effects whose kernel sums need a full support beyond the walls (dummy layers)
NEEDS_DUMMIES = ("shifting", "free_surface")


def build_particles(scene: Scene, physics: Physics) -> ParticleSet:
    """Fluid blocks on the cell-centred lattice, wall-surface particles, dummy layers.

    Dummy layers are generated only when a named effect needs them.
    """
    dx, d = scene.dx, scene.dim
    fluid = np.concatenate([lattice(b.lo, b.hi, dx) for b in scene.fluid])
    blocks = [(fluid, FLUID, None, -1)]
    if scene.walls:
        surface, normals, owner, dummy, d_owner = box_walls(
            scene.lo, scene.hi, dx, scene.walls, scene.wall_layers
        )
        blocks.append((surface, WALL, normals, -1))
        if any(name in physics for name in NEEDS_DUMMIES):
            blocks.append((dummy, DUMMY, None, -1))
    ps = ParticleSet.assemble(d, blocks, scene.rho0, dx**d)
    if scene.walls:
        nw = surface.shape[0]
        start = fluid.shape[0]
        ps.wall[start : start + nw] = owner
        if ps.kind[start + nw :].size:
            ps.wall[start + nw :] = d_owner
    if scene.initial_velocity is not None:
        ps.v[ps.fluid] = np.asarray(scene.initial_velocity(ps.x[ps.fluid]), dtype=float)
    return ps


def set_wall_velocities(ps: ParticleSet, physics: Physics, t: float) -> None:
    """Give moving walls their velocity at time t (so the first dt sees the lid)."""
    for term in physics.hooks["wall_velocity"]:
        term.set_velocity(ps, t)


class Simulation:
    """A run of a scene.

    Parameters
    ----------
    scene : Scene
        Validated on construction.
    particles : ParticleSet, optional
        Initial state (default: built from the scene).
    """

    def __init__(self, scene: Scene, particles: ParticleSet | None = None) -> None:
        self.scene = scene.validate()
        self.physics = Physics(scene)
        self.particles = (
            particles if particles is not None else build_particles(scene, self.physics)
        )
        self.t = 0.0
        self.steps = 0
        self.records: list[StepRecord] = []
        self.cache: dict = {}
        self.wall_time = 0.0
        self.observers: list[Callable[[Simulation, StepRecord], None]] = []
        set_wall_velocities(self.particles, self.physics, self.t)

    def next_dt(self, until: float) -> float:
        """The adaptive time step, shortened to land exactly on `until`."""
        dt = time_step(self.particles, self.scene, self.physics)
        remaining = until - self.t
        if dt >= remaining * (1 - 1e-9):
            return remaining
        if dt > 0.5 * remaining:  # avoid a sliver step just before `until`
            return 0.5 * remaining
        return dt

    def step(self, until: float | None = None) -> StepRecord:
        """Advance by one step (not beyond `until`, default the scene's end time)."""
        until = self.scene.time.t_end if until is None else until
        dt = self.next_dt(until)
        if dt < self.scene.time.dt_min:
            raise RuntimeError(
                f"time step {dt:.3g} fell below scene.time.dt_min at t = {self.t:.6g}"
            )
        t0 = time.perf_counter()
        rec = advance(self.particles, self.scene, self.physics, self.t, dt, self.cache)
        self.wall_time += time.perf_counter() - t0
        self.t = rec.t if abs(rec.t - until) > 1e-12 * max(1.0, abs(until)) else until
        rec.t = self.t
        self.steps += 1
        self.records.append(rec)
        for observer in self.observers:
            observer(self, rec)
        return rec

    def run(self, t_end: float | None = None, stops: list[float] | None = None) -> list[StepRecord]:
        """Step until `t_end`, landing exactly on every time in `stops` on the way."""
        t_end = self.scene.time.t_end if t_end is None else t_end
        marks = [*sorted(s for s in stops or [] if self.t < s < t_end), t_end]
        for mark in marks:
            while self.t < mark * (1 - 1e-12) - 1e-15:
                self.step(mark)
        return self.records

    def active_effects(self) -> list[str]:
        """Names of the physics terms this run built and calls."""
        return self.physics.active()

    def summary(self) -> dict:
        """Totals of the run: particles, steps, wall time, time split, solver statistics."""
        ps = self.particles
        split = {k: 0.0 for k in ("neighbours", "assembly", "solve", "rest")}
        for r in self.records:
            for k in split:
                split[k] += r.timings.get(k, 0.0)
        its = np.array([r.iterations for r in self.records]) if self.records else np.zeros(1)
        return {
            "case": self.scene.name,
            "particles": int(ps.fluid.sum()),
            "particles_by_kind": ps.counts(),
            "steps": self.steps,
            "t": self.t,
            "wall_time_s": self.wall_time,
            "ms_per_step": 1e3 * self.wall_time / max(self.steps, 1),
            "us_per_particle_step": 1e6 * self.wall_time / max(self.steps * int(ps.fluid.sum()), 1),
            "time_split_s": split,
            "solver": {
                "laplacian": self.scene.solver.laplacian,
                "method": self.scene.solver.method,
                "preconditioner": self.scene.solver.preconditioner,
                "rtol": self.scene.solver.rtol,
                "iterations_mean": float(its.mean()),
                "iterations_max": int(its.max()),
                "unconverged_steps": int(sum(not r.converged for r in self.records)),
                "max_residual": max((r.residual for r in self.records), default=0.0),
            },
            "max_div_u": max((r.max_div for r in self.records), default=0.0),
            "active_effects": self.active_effects(),
        }

    def history(self) -> dict[str, np.ndarray]:
        """Per-step records as columns."""
        if not self.records:
            return {}
        cols = {k: [] for k in asdict(self.records[0]) if k != "timings"}
        for r in self.records:
            for k in cols:
                cols[k].append(getattr(r, k))
        return {k: np.asarray(v) for k, v in cols.items()}


def kinetic_energy(ps: ParticleSet) -> float:
    """Kinetic energy of the fluid particles."""
    f = ps.kind == FLUID
    return float(0.5 * (ps.m[f] * (ps.v[f] ** 2).sum(axis=1)).sum())
