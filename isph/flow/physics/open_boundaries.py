"""Open boundaries: an inflow with a prescribed velocity and an outflow.

A scene names ``open_boundaries`` with an ``inflow`` and an ``outflow`` on two faces
of its domain box that are not walls.  Beyond each such face lies a buffer of
``layers`` lattice layers (at least the kernel's support, as wall layers are):

* **inflow buffer**: boundary particles (kind WALL) carrying the prescribed velocity
  u_in(x, t), moved with it; their velocity is the projection's wall data c_B, their
  pressure is extrapolated from the fluid as a wall particle's is, with the
  acceleration du_in/dt in its Neumann offset.  A buffer particle that crosses the
  face becomes fluid (with the velocity it has), and a new buffer particle takes its
  place one buffer length behind it (the same lane), so the buffer stays full;
* **outflow buffer**: a fluid particle that crosses the outflow face becomes a
  boundary particle, which moves with its velocity; past the buffer's end it is
  parked.  ``kind = "pressure"`` (default): its velocity stays the one it crossed with
  and its pressure is p = 0, data (a Dirichlet condition: no extrapolation), so the
  pressure problem is not closed and the outflow's pressure level is zero;
  ``"zero_gradient"``: its velocity is the Shepard mean u_F of the fluid velocities in
  its kernel support (deeper in the buffer: the nearest such particle's across the
  outflow) and its pressure is extrapolated as a wall's; ``"convective"``: du/dt +
  U_n du/dn = 0 (Orlanski's radiation condition with the particle's own outward speed
  U_n), upwind from the fluid's mean, u <- u + min(1, U_n dt / delta) (u_F - u) with
  delta the distance along the normal to the fluid neighbours' mean position.

With a velocity outflow the pressure problem is closed (velocity data on every
boundary, the level its mean): the net flux of the discrete boundary data is taken
off the outflow particles alone
(:func:`isph.flow.projection.gauge.compatible_boundary_flux`), so mass leaves as it
enters.  Both buffers enter the step as boundary data only, so the projection's
operators and their non-expansive bound are those of a walled scene.

The particle count is kept: removed particles are parked in a reserve block beyond
the outflow buffer (out of every fluid support, so no step computes with them), and
new inflow particles are taken from it; ``reserve`` sets its size in buffer lengths.
Each step records the fluid mass that entered and left (``StepRecord.mass_in``,
``mass_out``), and the energy books the mechanical energy carried in and out
(``open.in``, ``open.out``).  The buffer-particle method follows Lastiwka, Basa &
Quinlan (2009), Int. J. Numer. Meth. Fluids 61:709, and the inlet/outlet managers of
PySPH (Ramachandran et al. 2021); the pressure outflow (velocity carried out, p
prescribed) is the usual SPH outlet (Tafuni et al. 2018, Comput. Methods Appl. Mech.
Eng. 342:604).  Measured in docs/scenes.md, "Open boundaries".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from ...errors import InputError, SolverBreakdownError
from ...geometry import SIDES, lattice, side_axis
from ...kernels import get_kernel
from ...particles import FLUID, WALL, ParticleSet
from .base import Param, Physics, Term, register

if TYPE_CHECKING:
    from ..projection.context import StepContext

__all__ = ["INFLOW", "OUTFLOW", "RESERVE", "Exchange", "OpenBoundaries"]

#: the ``ParticleSet.wall`` labels of the buffers and the reserve (beyond the solids')
INFLOW, OUTFLOW, RESERVE = 120, 121, 122


@dataclass(frozen=True)
class Exchange:
    """What one step's exchange did: the particles that became fluid at the inflow
    (`entered`) and those that left it at the outflow (`left`), as indices."""

    entered: np.ndarray
    left: np.ndarray


def _side(value: Any, scene) -> bool:
    return isinstance(value, str) and value in SIDES[: 2 * scene.dim] and value not in scene.walls


def _inflow(value: Any, scene) -> bool:
    if not isinstance(value, dict) or set(value) - {"side", "velocity"} or "side" not in value:
        return False
    if not _side(value["side"], scene):
        return False
    vel = value.get("velocity")
    if callable(vel):
        return True
    v = np.asarray(vel, dtype=float)
    return v.shape == (scene.dim,) and bool(np.isfinite(v).all())


#: the outflow's velocity conditions
OUTFLOW_KINDS = ("pressure", "zero_gradient", "convective")


def _outflow(value: Any, scene) -> bool:
    return (isinstance(value, dict) and set(value) <= {"side", "kind"} and "side" in value
            and _side(value["side"], scene)
            and value.get("kind", "pressure") in OUTFLOW_KINDS)  # fmt: skip


class OpenBoundaries(Term):
    """An inflow u = u_in(x, t) and an outflow (p = 0 by default) through buffer layers
    of boundary particles, particles created at the inflow and removed at the outflow
    (see the module docstring; Lastiwka, Basa & Quinlan 2009)."""

    NAME = "open_boundaries"
    PARAMS = {
        "inflow": Param(None, _inflow,
                        "{'side': a face that is no wall, 'velocity': vector or u(x, t)}", "m/s"),
        "outflow": Param(None, _outflow, "{'side': a face that is no wall, 'kind': "
                         "'pressure' (default), 'zero_gradient' or 'convective'}"),
        "layers": Param(0, lambda v, s: isinstance(v, int) and v >= 0,
                        "buffer layers (0: scene.wall_layers)"),
        "reserve": Param(2.0, lambda v, s: 0 < float(v) < 100,
                         "parked particles, in inflow buffers"),
    }  # fmt: skip

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        inflow, outflow = self.params["inflow"], self.params["outflow"]
        if inflow["side"] == outflow["side"]:
            raise InputError("effect 'open_boundaries': inflow and outflow need two faces")
        self.layers = self.params["layers"] or scene.wall_layers
        self.length = self.layers * scene.dx
        vel = inflow.get("velocity", np.zeros(scene.dim))
        self._velocity = vel if callable(vel) else _uniform(np.asarray(vel, dtype=float))
        self.sides = (inflow["side"], outflow["side"])
        self.kind = outflow.get("kind", "pressure")
        self._next_id: int | None = None
        self._spots = self._reserve_spots()
        reach = get_kernel(scene.kernel).support * scene.h
        if self.length < reach:
            raise InputError(
                f"effect 'open_boundaries': layers = {self.layers} make buffers "
                f"{self.length:.3g} deep, less than the kernel's support {reach:.3g}"
            )

    def bind(self, physics: Physics) -> None:
        periodic = physics.periodic_axes(self.scene.dim)
        for side in self.sides:
            if periodic[side_axis(side)[0]]:
                raise InputError(f"effect 'open_boundaries': side {side!r} is on a periodic axis")

    # --- geometry ------------------------------------------------------------------
    def _face(self, side: str) -> tuple[int, int, float]:
        a, sgn = side_axis(side)
        return a, sgn, float(self.scene.hi[a] if sgn > 0 else self.scene.lo[a])

    def _slab(self, side: str, start: float, depth: float) -> np.ndarray:
        """Lattice points of the slab from `start` to `start + depth` (in units of the
        face's outward direction) beyond `side`, across the domain."""
        a, sgn, face = self._face(side)
        lo, hi = np.array(self.scene.lo, float), np.array(self.scene.hi, float)
        near, far = face + sgn * start, face + sgn * (start + depth)
        lo[a], hi[a] = min(near, far), max(near, far)
        return lattice(lo, hi, self.scene.dx)

    def open_sides(self) -> dict[str, float]:
        """The faces the term opens and its buffers' depth (the walls beside them run on
        through the buffers)."""
        return dict.fromkeys(self.sides, self.length)

    def _reserve_spots(self) -> np.ndarray:
        """The reserve's lattice points: beyond the outflow buffer by two supports (out
        of reach of all fluid), twice as deep as the reserve holds at the start."""
        sc = self.scene
        layers = max(1, round(float(self.params["reserve"]) * self.layers))
        support = 2.0 * 2.0 * sc.h  # two supports of any registered kernel (kappa <= 2)
        return self._slab(self.sides[1], self.length + support, 2 * layers * sc.dx)

    def buffer_particles(self) -> list[tuple[np.ndarray, int, int]]:
        """(points, kind, label) of the inflow and outflow buffers and the reserve (its
        nearer half filled)."""
        inflow = self._slab(self.sides[0], 0.0, self.length)
        outflow = self._slab(self.sides[1], 0.0, self.length)
        spots = self._spots
        a, sgn, _ = self._face(self.sides[1])
        near = np.argsort(sgn * spots[:, a], kind="stable")[: spots.shape[0] // 2]
        return [(inflow, WALL, INFLOW), (outflow, WALL, OUTFLOW),
                (spots[np.sort(near)], WALL, RESERVE)]  # fmt: skip

    def buffer_rows(self, ps: ParticleSet) -> np.ndarray:
        """The open boundaries' boundary particles (bool (n,)): data without ghost fits."""
        return (ps.kind == WALL) & (ps.wall >= INFLOW)

    def outflow_rows(self, ps: ParticleSet) -> np.ndarray:
        """The outflow's particles (they take the closed problem's flux correction)."""
        return _labelled(ps, OUTFLOW)

    def pressure_rows(self, ps: ParticleSet) -> np.ndarray:
        """A pressure outflow's particles, at p = 0."""
        if self.kind != "pressure":
            return np.zeros(ps.n, dtype=bool)
        return self.outflow_rows(ps)

    # --- velocities ----------------------------------------------------------------
    def _inflow_velocity(self, x: np.ndarray, t: float) -> np.ndarray:
        v = np.asarray(self._velocity(x, t), dtype=float)
        if v.shape != x.shape or not np.isfinite(v).all():
            raise InputError(
                f"effect 'open_boundaries': the inflow velocity must return finite values of "
                f"shape {x.shape}; got {v.shape} at t = {t:.6g}"
            )
        return v

    def set_wall_velocity(self, ps: ParticleSet, t: float) -> None:
        """The inflow's velocity at t; the outflow buffer starts with the scene's
        initial velocity (the fluid's continued), if it names one."""
        on = _labelled(ps, INFLOW)
        ps.v[on] = self._inflow_velocity(ps.x[on], t)
        out = self.outflow_rows(ps)
        if self.scene.initial_velocity is not None and out.any():
            ps.v[out] = np.asarray(self.scene.initial_velocity(ps.x[out]), dtype=float)

    def wall_velocity(self, ctx: StepContext) -> None:
        """The inflow particles take u_in at t + dt (its change their acceleration) and
        move with the step's mean; the outflow ones the zero-gradient velocity and move
        with it."""
        ps, t, dt = ctx.particles, ctx.t, ctx.dt
        on = np.flatnonzero(_labelled(ps, INFLOW))
        old = self._inflow_velocity(ps.x[on], t)
        new = self._inflow_velocity(ps.x[on], t + dt)
        ps.v[on] = new
        ctx.wall_acceleration[on] = (new - old) / dt
        ctx.wall_displacement[on] = 0.5 * (old + new) * dt
        out = np.flatnonzero(self.outflow_rows(ps))
        if out.size and ctx.nl is not None and self.kind != "pressure":
            mean, centre, reached = _fluid_means(ctx, out)
            v = ps.v[out]
            mean[~reached] = _along_lanes(ps.x[out], reached, mean, self._face(self.sides[1])[0])
            reached[:] = True
            if self.kind == "convective":  # du/dt + U_n du/dn = 0, upwind from the fluid's
                a, sgn, _ = self._face(self.sides[1])
                gap = np.maximum(sgn * (ps.x[out, a] - centre[:, a]), 0.5 * self.scene.dx)
                rate = np.minimum(np.maximum(sgn * v[:, a], 0.0) * dt / gap, 1.0)
                v[reached] += rate[reached, None] * (mean[reached] - v[reached])
            else:
                v[reached] = mean[reached]
            ps.v[out] = v
        ctx.wall_displacement[out] = ps.v[out] * dt  # a pressure outflow's: as it crossed

    # --- the exchange after a step --------------------------------------------------
    def exchange(self, ps: ParticleSet, t: float) -> Exchange:
        """Inflow particles past the face become fluid (each replaced one buffer length
        behind), fluid past the outflow face joins the outflow buffer, outflow particles
        past its end are parked in the reserve; returns the change of the fluid."""
        if self._next_id is None:
            self._next_id = int(ps.extra["id"].max()) + 1 if ps.n else 0
        a_in, s_in, f_in = self._face(self.sides[0])
        depth_in = s_in * (ps.x[:, a_in] - f_in)  # > 0 beyond the inflow face
        entered = np.flatnonzero(_labelled(ps, INFLOW) & (depth_in < 0))
        a_out, s_out, f_out = self._face(self.sides[1])
        depth_out = s_out * (ps.x[:, a_out] - f_out)
        left = np.flatnonzero((ps.kind == FLUID) & (depth_out > 0))
        gone = np.flatnonzero(self.outflow_rows(ps) & (depth_out > self.length))
        # the replacements of the entered ones, one buffer length behind each
        fresh = ps.x[entered].copy()
        fresh[:, a_in] += s_in * self.length
        ps.kind[entered] = FLUID
        ps.wall[entered] = -1
        ps.kind[left] = WALL
        ps.wall[left] = OUTFLOW
        self._place(ps, fresh, t)  # from the reserve first: it has room for the parked
        self._park(ps, gone)
        return Exchange(entered, left)

    def _park(self, ps: ParticleSet, idx: np.ndarray) -> None:
        """Return particles to the reserve (at its free lattice points)."""
        if not idx.size:
            return
        spots = self._free_reserve_spots(ps, idx.size)
        ps.x[idx] = spots
        ps.v[idx] = 0.0
        ps.p[idx] = 0.0
        ps.wall[idx] = RESERVE

    def _free_reserve_spots(self, ps: ParticleSet, count: int) -> np.ndarray:
        sc = self.scene
        reserve = self._spots
        taken = _labelled(ps, RESERVE)
        key = _keys(reserve, sc.lo, sc.dx)
        used = set(map(tuple, _keys(ps.x[taken], sc.lo, sc.dx))) if taken.any() else set()
        free = [k for k in range(reserve.shape[0]) if tuple(key[k]) not in used]
        if len(free) < count:
            raise SolverBreakdownError(
                "effect 'open_boundaries': the reserve holds no free place for the particles "
                "leaving the outflow buffer (a larger 'reserve')"
            )
        return reserve[free[:count]]

    def _place(self, ps: ParticleSet, points: np.ndarray, t: float) -> None:
        """New inflow particles at `points`, taken from the reserve."""
        if not points.shape[0]:
            return
        pool = np.flatnonzero(_labelled(ps, RESERVE))
        if pool.size < points.shape[0]:
            raise SolverBreakdownError(
                f"effect 'open_boundaries': the reserve ran out at t = {t:.6g} "
                f"({pool.size} parked, {points.shape[0]} needed; set a larger 'reserve')"
            )
        idx = pool[-points.shape[0]:]  # the last parked first: the reserve stays packed
        ps.x[idx] = points
        ps.v[idx] = self._inflow_velocity(points, t)
        ps.p[idx] = 0.0
        ps.wall[idx] = INFLOW
        ps.rho[idx] = self.scene.rho0
        ps.m[idx] = self.scene.rho0 * self.scene.dx**self.scene.dim
        ids = np.arange(self._next_id, self._next_id + idx.size)
        ps.extra["id"][idx] = ids  # a new particle: a new id
        self._next_id += idx.size

    # --- memory ---------------------------------------------------------------------
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return {}, {"next_id": self._next_id}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self._next_id = meta.get("next_id")


def _labelled(ps: ParticleSet, label: int) -> np.ndarray:
    """The boundary particles of the buffer or reserve `label` (bool (n,))."""
    return (ps.kind == WALL) & (ps.wall == label)


def _uniform(v: np.ndarray) -> Callable[[np.ndarray, float], np.ndarray]:
    return lambda x, t: np.broadcast_to(v, x.shape).copy()


def _keys(x: np.ndarray, lo, dx: float) -> np.ndarray:
    return np.rint((x - np.asarray(lo)) / dx - 0.5).astype(np.int64)


def _along_lanes(x: np.ndarray, reached: np.ndarray, value: np.ndarray, axis: int) -> np.ndarray:
    """For the rows not `reached` by fluid (deeper in the buffer), the value of the
    reached row nearest across the outflow (its lane): zero gradient along the normal."""
    if not reached.any():
        return value[~reached]
    lateral = np.delete(x, axis, axis=1)
    tree = cKDTree(lateral[reached])
    _, k = tree.query(lateral[~reached])
    return value[reached][k]


def _fluid_means(ctx: StepContext, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Shepard means sum_j W_ij V_j q_j / sum_j W_ij V_j over the fluid neighbours j
    of each row of the velocity and the position (rows (k, d) each), and which rows
    have fluid in reach (k,)."""
    nl, ps = ctx.nl, ctx.particles
    fluid = ps.kind == FLUID
    kernel = get_kernel(ctx.scene.kernel)
    u, x = np.zeros((rows.size, ps.dim)), np.zeros((rows.size, ps.dim))
    reached = np.zeros(rows.size, dtype=bool)
    for k, i in enumerate(rows):
        sl = slice(nl.indptr[i], nl.indptr[i + 1])
        js = nl.indices[sl]
        w = kernel.W(nl.r[sl], nl.h[i], ps.dim) * ps.volume[js] * fluid[js]
        total = w.sum()
        if total > 0:
            reached[k] = True
            u[k] = w @ ps.v[js] / total
            x[k] = ps.x[i] - w @ nl.dx[sl] / total  # x_i - (x_i - x_j) averaged
    return u, x, reached


register(OpenBoundaries)
