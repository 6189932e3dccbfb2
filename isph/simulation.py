"""The time loop: particles from a scene, adaptive dt, steps, records, observers."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from .errors import SolverBreakdownError
from .geometry import box_walls, jitter, lattice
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
    if scene.jitter > 0:
        f = ps.fluid
        ps.x[f] = jitter(ps.x[f], dx, scene.jitter, seed=1)
        for a in np.flatnonzero(physics.periodic_axes(d)):
            length = scene.hi[a] - scene.lo[a]
            ps.x[f, a] = scene.lo[a] + np.mod(ps.x[f, a] - scene.lo[a], length)
    if scene.initial_velocity is not None:
        ps.v[ps.fluid] = np.asarray(scene.initial_velocity(ps.x[ps.fluid]), dtype=float)
    if scene.initial_pressure is not None:
        ps.p[ps.fluid] = np.asarray(scene.initial_pressure(ps.x[ps.fluid]), dtype=float)
    return ps


#: cache entries derived from the positions alone (rebuilt identically after a restart)
TRANSIENT = ("geometry",)


def _solver_cache_state(entry: dict, arrays: dict) -> dict:
    """The preconditioner cache as JSON meta plus the CSR arrays of its source matrix.

    The factorisation itself is rebuilt from that matrix on restore, so a resumed
    run preconditions exactly as the uninterrupted one.
    """
    # "_" keys (the fixed system's gauge and pinned matrices) are rebuilt on restore
    meta = {k: v for k, v in entry.items() if k != "preconditioner" and not k.startswith("_")}
    pc = entry.get("preconditioner")
    if pc is not None and pc.get("matrix") is not None:
        M = pc["matrix"]
        for part in ("data", "indices", "indptr"):
            arrays[f"cache.solver.matrix.{part}"] = np.array(getattr(M, part))
        meta["preconditioner"] = {"name": pc["name"], "shape": list(pc["shape"]), "age": pc["age"]}
    return meta


def _solver_cache_restore(meta: dict, arrays: dict) -> dict:
    import scipy.sparse as sp

    entry = {k: v for k, v in meta.items() if k != "preconditioner"}
    pc = meta.get("preconditioner")
    if isinstance(pc, dict) and "object" in pc:  # in-memory snapshot: keep as is
        entry["preconditioner"] = pc
    elif pc is not None and "cache.solver.matrix.data" in arrays:
        shape = tuple(pc["shape"])
        M = sp.csr_matrix(
            tuple(
                np.array(arrays[f"cache.solver.matrix.{p}"]) for p in ("data", "indices", "indptr")
            ),
            shape=shape,
        )
        entry["preconditioner"] = {**pc, "shape": shape, "object": None, "matrix": M}
    return entry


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
        # diagnostics each step overwrites, present from the start so that every
        # frame of a series holds the same arrays
        ps = self.particles
        ps.extra.setdefault("divergence", np.zeros(ps.n))
        if self.physics.hooks["surface"]:
            ps.extra.setdefault("free_surface", np.zeros(ps.n, dtype=np.int8))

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
        if dt < self.scene.time.dt_min:  # the velocities (or accelerations) blew up
            raise SolverBreakdownError(
                f"the time step {dt:.3g} fell below scene.time.dt_min at t = {self.t:.6g}: "
                "velocities or accelerations have grown without bound"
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

    # --- state save / restore (checkpoints, rollback of a failed step) ---------------

    def state(self, *, records: bool = True) -> tuple[dict[str, np.ndarray], dict]:
        """Everything a restart needs, as (arrays, meta); arrays are copies.

        ``arrays``: ``particles.<name>`` (every :meth:`ParticleSet.arrays` entry,
        extras included), ``cache.<key>`` (array warm starts) and, with
        `records`, the step records as columns ``records.<field>`` and
        ``records.timings.<key>``.  ``meta`` (JSON-able): ``t``, ``steps``,
        ``step`` (= steps), ``dt`` (of the last step, or None), ``records`` (how
        many), ``wall_time``, ``cache`` (non-array cache entries) and ``scene``
        (:meth:`Scene.to_dict`).  Without `records` the state stands for the first
        ``meta["records"]`` records of this run (a cheap in-memory snapshot).
        """
        arrays = {f"particles.{k}": np.array(v) for k, v in self.particles.arrays().items()}
        meta_cache = {}
        for key, value in self.cache.items():
            if key in TRANSIENT:
                continue
            if isinstance(value, np.ndarray):
                arrays[f"cache.{key}"] = value.copy()
            elif key == "solver":
                meta_cache[key] = _solver_cache_state(value, arrays)
            else:
                meta_cache[key] = value
        if records and self.records:
            arrays.update(self._record_columns(self.records))
        meta = {
            "t": self.t,
            "steps": self.steps,
            "step": self.steps,
            "dt": self.records[-1].dt if self.records else None,
            "records": len(self.records),
            "wall_time": self.wall_time,
            "cache": meta_cache,
            "scene": self.scene.to_dict(),
        }
        return arrays, meta

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> Simulation:
        """Return to a state from :meth:`state` (or a checkpoint of it); returns self.

        The particle set and cache are replaced by copies of the arrays.  Record
        columns, if present, replace the records; otherwise the records are cut
        back to the first ``meta["records"]`` (the rollback of a failed step).
        """
        prefix = "particles."
        self.particles = ParticleSet.from_arrays(
            {k[len(prefix) :]: np.array(v) for k, v in arrays.items() if k.startswith(prefix)}
        )
        self.t = float(meta["t"])
        self.steps = int(meta["steps"])
        self.wall_time = float(meta.get("wall_time", self.wall_time))
        self.cache = dict(meta.get("cache") or {})
        if "solver" in self.cache:
            self.cache["solver"] = _solver_cache_restore(self.cache["solver"], arrays)
        self.cache.update(
            {k[6:]: np.array(v) for k, v in arrays.items() if k.startswith("cache.") and
             not k.startswith("cache.solver.")}
        )  # fmt: skip
        if any(k.startswith("records.") for k in arrays):
            self.records = self._records_from_columns(arrays)
        else:
            del self.records[int(meta["records"]) :]
        return self

    @classmethod
    def from_state(cls, scene: Scene, arrays: dict[str, np.ndarray], meta: dict) -> Simulation:
        """A new simulation of `scene` continuing from a saved state."""
        sim = cls(scene, particles=ParticleSet.from_arrays(
            {k[10:]: v for k, v in arrays.items() if k.startswith("particles.")}
        ))  # fmt: skip
        return sim.restore(arrays, meta)

    @staticmethod
    def _record_columns(records: list[StepRecord]) -> dict[str, np.ndarray]:
        """Step records as arrays: ``records.<field>``, ``records.timings.<key>``."""
        from dataclasses import fields

        names = [f.name for f in fields(StepRecord) if f.name != "timings"]
        cols = {f"records.{k}": np.asarray([getattr(r, k) for r in records]) for k in names}
        for k in sorted({k for r in records for k in r.timings}):
            cols[f"records.timings.{k}"] = np.asarray([r.timings.get(k, np.nan) for r in records])
        return cols

    @staticmethod
    def _records_from_columns(arrays: dict[str, np.ndarray]) -> list[StepRecord]:
        """Inverse of :meth:`_record_columns` (missing timings are NaN there, absent here)."""
        from dataclasses import fields

        names = [f.name for f in fields(StepRecord) if f.name != "timings"]
        cols = {k: arrays[f"records.{k}"].tolist() for k in names if f"records.{k}" in arrays}
        pre = "records.timings."
        timings = {k[len(pre) :]: v.tolist() for k, v in arrays.items() if k.startswith(pre)}
        n = len(next(iter(cols.values()))) if cols else 0
        return [
            StepRecord(
                **{k: v[i] for k, v in cols.items()},
                timings={k: v[i] for k, v in timings.items() if v[i] == v[i]},  # drop NaN
            )
            for i in range(n)
        ]


def kinetic_energy(ps: ParticleSet) -> float:
    """Kinetic energy of the fluid particles."""
    f = ps.kind == FLUID
    return float(0.5 * (ps.m[f] * (ps.v[f] ** 2).sum(axis=1)).sum())
