"""The time loop: adaptive dt, steps, records, observers, and the state a restart needs.

The particles come from :func:`isph.flow.build.build_particles`, the records' column
form of checkpoints from :mod:`isph.flow.records`.
"""

from __future__ import annotations

import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable

import numpy as np

from ..errors import SolverBreakdownError
from ..particles import ParticleSet
from .build import apply_initial_fields, build_particles, check_particles
from .energy import balance
from .forces import SurfaceQuadrature, solid_forces, surface_quadrature
from .order import reorder_if_due
from .physics import Physics
from .projection import STAGES, StepRecord, StepState, advance, projection_form, time_step
from .records import column, record_columns, records_from_columns, scalar_fields
from .scene import Scene

__all__ = ["Simulation", "landing_times", "reached"]


def reached(t: float, mark: float) -> bool:
    """Whether time `t` is at (or past) `mark`, up to round-off: where a run that
    lands on `mark` stops (the run loop, the driver and the output schedule)."""
    return t >= mark * (1 - 1e-12) - 1e-15


#: stops nearer than this (relative to max(1, |t_end|)) to t_end are t_end: an output
#: time rounded to 12 digits just before t_end would otherwise leave a step of 1e-12
#: (measured: the dam break's last step of 2.9e-12 s gave pressures of 9e12 Pa)
LANDING_TOLERANCE = 1e-9


def landing_times(t: float, t_end: float, stops: Iterable[float]) -> list[float]:
    """The times a run from `t` lands on: the `stops` strictly between t and t_end
    (those within :data:`LANDING_TOLERANCE` of t_end merged into it), in order and
    once each, then t_end."""
    near = LANDING_TOLERANCE * max(1.0, abs(t_end))
    return [*sorted({float(s) for s in stops if t < s < t_end - near}), t_end]


class Simulation:
    """A run of a scene.

    Parameters
    ----------
    scene : Scene
        Checked on construction (:meth:`Scene.check`).
    particles : ParticleSet, optional
        Initial state (default: built from the scene), checked on construction
        (:func:`isph.flow.build.check_particles`: positions, walls, solids, volumes);
        the scene's ``initial_velocity`` / ``initial_pressure`` apply to it too.
    initial : bool
        Apply them (False: `particles` is a state to continue, :meth:`from_state`).
    """

    def __init__(
        self, scene: Scene, particles: ParticleSet | None = None, *, initial: bool = True
    ) -> None:
        self.scene = scene.check()
        self.physics = Physics(scene)
        if particles is None:
            self.particles = build_particles(scene, self.physics)
        else:
            self.particles = check_particles(particles, scene, self.physics.moving_solids())
            if initial:  # a state to continue (from_state) keeps its own fields
                apply_initial_fields(self.particles, scene)
        self.t = 0.0
        self.steps = 0
        self.records: list[StepRecord] = []
        self.step_state = StepState()
        self.wall_time = 0.0
        self.observers: list[Callable[[Simulation, StepRecord], None]] = []
        self._surfaces: list[SurfaceQuadrature] | None = None
        self.physics.set_wall_velocities(self.particles, self.t)  # the first dt sees the lid
        # diagnostics each step overwrites, present from the start so that every
        # frame of a series holds the same arrays
        ps = self.particles
        ps.extra.setdefault("id", np.arange(ps.n))  # follows a particle through re-sorts
        ps.extra.setdefault("divergence", np.zeros(ps.n))
        if self.physics.free_surface:
            ps.extra.setdefault("free_surface", np.zeros(ps.n, dtype=np.int8))
        if self.physics.provides("exchange"):  # who entered (+1) and left (-1) the fluid
            ps.extra.setdefault("open", np.zeros(ps.n, dtype=np.int8))

    @property
    def surfaces(self) -> list[SurfaceQuadrature]:
        """Each solid's surface cells where the scene gives it (built on first use;
        :meth:`_forces` moves a moving solid's with it)."""
        if self._surfaces is None:
            sc = self.scene
            self._surfaces = [surface_quadrature(s.shape, sc.lo, sc.hi, sc.dx) for s in sc.solids]
        return self._surfaces

    def _forces(self) -> dict[str, float]:
        """The forces on the solids where they are now (moving ones moved with their
        surface cells, which carry the solid's velocity)."""
        sc = self.scene
        mu = sc.rho0 * self.physics.viscosity
        placed = self.physics.place_solids(sc.solids, self.t)
        surfaces, rigid = [], []
        for k, (solid, q) in enumerate(zip(placed, self.surfaces, strict=True)):
            if solid is sc.solids[k]:
                surfaces.append(q)
                rigid.append(None)
                continue
            R, b = solid.shape.rotation, solid.shape.translation
            surfaces.append(SurfaceQuadrature(q.points @ R.T + b, q.normals @ R.T, q.weights,
                                              q.centre @ R.T + b))  # fmt: skip
            rigid.append(lambda x, k=k: self.physics.solid_velocity(k, x, self.t))
        return solid_forces(self.particles, placed, surfaces, sc.h, sc.dx, mu, rigid)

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
        reorder_if_due(self)
        rec = advance(self.particles, self.scene, self.physics, self.t, dt, self.step_state)
        if self.scene.solids:
            rec.forces = self._forces()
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
        for mark in landing_times(self.t, t_end, stops or []):
            while not reached(self.t, mark):
                self.step(mark)
        return self.records

    def active_effects(self) -> list[str]:
        """Names of the physics terms this run built and calls."""
        return self.physics.active()

    def summary(self) -> dict:
        """Totals of the run: particles, steps, wall time, time split, solver statistics,
        the most spray particles in a step, the energy books' balance."""
        ps = self.particles
        split = dict.fromkeys(STAGES, 0.0)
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
                "weights": self.scene.projection.weights,
                "form": projection_form(self.scene, self.physics),
                "method": self.scene.solver.method,
                "preconditioner": self.scene.solver.preconditioner,
                "rtol": self.scene.solver.rtol,
                # the tolerances solved to ("auto" resolved): median and range over the steps
                "rtol_used": _spread([r.rtol for r in self.records]),
                "iterations_mean": float(its.mean()),
                "iterations_max": int(its.max()),
                "unconverged_steps": int(sum(not r.converged for r in self.records)),
                "max_residual": max((r.residual for r in self.records), default=0.0),
                "backend": self.scene.solver.backend,
                "fallbacks": dict(Counter(f for r in self.records for f in r.fallbacks)),
            },
            "max_div_u": max((r.max_div for r in self.records), default=0.0),
            "spray_max": max((r.spray for r in self.records), default=0),
            "energy": self.energy_balance(),
            "active_effects": self.active_effects(),
        }

    def energy_balance(self) -> dict | None:
        """The run's energy books summed (:func:`isph.flow.energy.balance`), JSON-able,
        with the residual relative to max |E| over the run and whether it exceeds
        ``scene.output.energy_residual`` (a warning when it does); None before the
        first step (or for records without books)."""
        books = [r.energy for r in self.records if r.energy]
        total = balance(books, self.physics.names_providing("body_force"))
        if total is None:
            return None
        out = total.as_dict()
        scale = max([abs(books[0]["start"])] + [abs(b["end"]) for b in books])
        bound = self.scene.output.energy_residual
        out["residual_relative"] = abs(total.residual) / scale if scale > 0 else 0.0
        out["residual_bound"] = bound
        out["residual_exceeded"] = bool(out["residual_relative"] > bound)
        if out["residual_exceeded"]:
            warnings.warn(
                f"{self.scene.name}: the energy books leave a residual of "
                f"{out['residual_relative']:.3g} of max |E|, above "
                f"scene.output.energy_residual = {bound:.3g}: an entry is missing or wrong",
                RuntimeWarning,
                stacklevel=2,
            )
        return out

    def history(self) -> dict[str, np.ndarray]:
        """Per-step records as columns."""
        if not self.records:
            return {}
        return {k: column(self.records, k) for k in scalar_fields()}

    # --- state save / restore (checkpoints, rollback of a failed step) ---------------

    def state(self, *, records: bool = True) -> tuple[dict[str, np.ndarray], dict]:
        """Everything a restart needs, as (arrays, meta); arrays are copies.

        ``arrays``: ``particles.<name>`` (every :meth:`ParticleSet.arrays` entry,
        extras included), ``state.<name>`` (:meth:`StepState.state_dict`),
        ``physics.<term>.<name>`` (the terms' memories, :meth:`Physics.state_dict`) and,
        with `records`, the step records as columns ``records.<field>`` and
        ``records.timings.<key>``.  ``meta`` (JSON-able): ``t``, ``steps``,
        ``step`` (= steps), ``dt`` (of the last step, or None), ``records`` (how
        many), ``wall_time``, ``state`` (the step state's meta), ``physics`` (the
        terms') and ``scene`` (:meth:`Scene.to_dict`).  Without `records` the state
        stands for the first ``meta["records"]`` records of this run (a cheap in-memory
        snapshot).
        """
        arrays = {f"particles.{k}": np.array(v) for k, v in self.particles.arrays().items()}
        step_arrays, step_meta = self.step_state.state_dict()
        arrays.update({f"state.{k}": v for k, v in step_arrays.items()})
        physics_arrays, physics_meta = self.physics.state_dict()
        arrays.update({f"physics.{k}": v for k, v in physics_arrays.items()})
        if records and self.records:
            arrays.update(record_columns(self.records))
        meta = {
            "t": self.t,
            "steps": self.steps,
            "step": self.steps,
            "dt": self.records[-1].dt if self.records else None,
            "records": len(self.records),
            "wall_time": self.wall_time,
            "state": step_meta,
            "physics": physics_meta,
            "scene": self.scene.to_dict(),
        }
        return arrays, meta

    def restore(self, arrays: dict[str, np.ndarray], meta: dict) -> Simulation:
        """Return to a state from :meth:`state` (or a checkpoint of it); returns self.

        The particle set and step state are replaced by copies of the arrays.
        Record columns, if present, replace the records; otherwise the records are
        cut back to the first ``meta["records"]`` (the rollback of a failed step).
        """
        prefix = "particles."
        self.particles = ParticleSet.from_arrays(
            {k[len(prefix) :]: np.array(v) for k, v in arrays.items() if k.startswith(prefix)}
        )
        self.t = float(meta["t"])
        self.steps = int(meta["steps"])
        self.wall_time = float(meta.get("wall_time", self.wall_time))
        geometry = self.step_state.geometry  # positions are restored too: still valid
        self.step_state = StepState()
        self.step_state.load_state_dict(
            {k[6:]: v for k, v in arrays.items() if k.startswith("state.")}, meta.get("state") or {}
        )
        if geometry is not None and self.physics.fixed_frame:
            self.step_state.geometry = geometry
        self.physics.load_state_dict(_physics_arrays(arrays, meta, self.physics),
                                     meta.get("physics") or {})  # fmt: skip
        if any(k.startswith("records.") for k in arrays):
            self.records = records_from_columns(arrays)
        else:
            del self.records[int(meta["records"]) :]
        return self

    @classmethod
    def from_state(cls, scene: Scene, arrays: dict[str, np.ndarray], meta: dict) -> Simulation:
        """A new simulation of `scene` continuing from a saved state."""
        sim = cls(scene, particles=ParticleSet.from_arrays(
            {k[10:]: v for k, v in arrays.items() if k.startswith("particles.")}
        ), initial=False)  # fmt: skip
        return sim.restore(arrays, meta)


def _spread(values: list[float]) -> dict[str, float]:
    """{median, min, max} of finite values (empty: {})."""
    v = np.asarray([x for x in values if x == x], dtype=float)
    if not v.size:
        return {}
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def _physics_arrays(arrays: dict[str, np.ndarray], meta: dict, physics: Physics) -> dict:
    """The terms' memories of a saved state (``physics.<term>.<key>``).  A state saved
    before the terms kept their own holds a positions source's potential as the step
    state's ``relaxation`` (every particle's): it becomes that term's."""
    pre = "physics."
    out = {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)}
    legacy = arrays.get("state.relaxation")
    if "physics" not in meta and legacy is not None:
        for term in physics.position_sources():
            out[f"{term.NAME}.ids"] = np.arange(len(legacy))
            out[f"{term.NAME}.values"] = np.array(legacy)
    return out
