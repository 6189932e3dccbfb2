"""Solids with prescribed rigid motion: a towed or oscillating cylinder, a rotating paddle.

``moving_solids`` maps a solid's name to its motion about a centre c0 (default the
centre of the shape's bounds): a translation and a rotation,

    x(t) = c0 + d(t) + R(theta(t)) (X - c0),

with ``displacement`` d(t) (a callable, or ``velocity`` V for d = V t) and ``angle``
theta(t) (2D: radians; 3D: a rotation vector, axis times angle; a callable, or
``angular_velocity`` for theta = Omega t).  The solid's wall particles are placed
exactly by that map every step (from their place at t to t + dt: no drift), carry
the rigid velocity V + Omega x (x_s - c) of their closest surface point x_s (central
differences of d and theta where they are callables) as their no-slip value, and
the acceleration of that velocity enters the wall pressures as a moving wall's does.
The solid's shape moves with it (:meth:`MovingSolids.place_solids`): the mirrors, the clamp,
the checks and the forces use it at the step's times.  A motion starts where its
shape is given: d(0) = 0 and theta(0) = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import InputError
from ...particles import WALL
from ...shapes import Transformed, rotation_2d
from ..solids import SOLID_BASE
from .base import Param, Physics, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext
    from ..solids import Solid

#: the times a motion's path is checked at against the domain (end points included)
PATH_SAMPLES = 201
#: the step of the central differences of callable motions (relative to 1 + |t|)
EPSILON = 1e-6


def _motions(value: Any, scene: Any) -> bool:
    if not isinstance(value, dict) or not value:
        return False
    names = {s.label(k) for k, s in enumerate(scene.solids)}
    keys = {"velocity", "displacement", "angular_velocity", "angle", "centre"}
    return all(name in names and isinstance(m, dict) and set(m) <= keys
               for name, m in value.items())  # fmt: skip


def _rotation(angle: np.ndarray, dim: int) -> np.ndarray:
    """R of a 2D angle or a 3D rotation vector (Rodrigues)."""
    if dim == 2:
        return rotation_2d(float(np.asarray(angle).reshape(-1)[0]))
    w = np.asarray(angle, dtype=float)
    th = float(np.linalg.norm(w))
    if th == 0.0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


class Motion:
    """One solid's prescribed motion (see the module docstring)."""

    def __init__(self, params: dict[str, Any], centre: np.ndarray, dim: int, name: str) -> None:
        self.dim, self.c0 = dim, np.asarray(params.get("centre", centre), dtype=float)
        self.name = name
        spin_size = 1 if dim == 2 else 3
        self.displacement = self._path(params, "displacement", "velocity", dim, name)
        self.angle = self._path(params, "angle", "angular_velocity", spin_size, name)
        start = np.concatenate([self.displacement(0.0), self.angle(0.0)])
        if not np.isfinite(start).all() or np.abs(start).max() > 0:
            raise InputError(f"moving_solids[{name!r}]: the motion must start where the "
                             f"shape is given (displacement and angle 0 at t = 0)")  # fmt: skip

    @staticmethod
    def _path(params, position: str, rate: str, size: int, name: str) -> Callable:
        if position in params and rate in params:
            raise InputError(f"moving_solids[{name!r}]: give {position} or {rate}, not both")
        if position in params:
            f = params[position]
            if not callable(f):
                raise InputError(f"moving_solids[{name!r}].{position} must be a callable of t")
            return lambda t: np.asarray(f(t), dtype=float).reshape(size)
        v = np.asarray(params.get(rate, np.zeros(size)), dtype=float).reshape(-1)
        if v.size != size or not np.isfinite(v).all():
            raise InputError(f"moving_solids[{name!r}].{rate} must be {size} finite numbers")
        return lambda t: v * t

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(R, c): the rotation and the centre's place at time t."""
        return _rotation(self.angle(t), self.dim), self.c0 + self.displacement(t)

    def velocity(self, x: np.ndarray, t: float) -> np.ndarray:
        """The rigid velocity at points x (n, d) at time t."""
        e = EPSILON * (1.0 + abs(t))
        v = (self.displacement(t + e) - self.displacement(t - e)) / (2 * e)
        w = (self.angle(t + e) - self.angle(t - e)) / (2 * e)
        _, c = self.pose(t)
        r = x - c
        if self.dim == 2:
            return v + float(w[0]) * np.column_stack([-r[:, 1], r[:, 0]])
        return v + np.cross(w, r)

    def carry(self, x: np.ndarray, t0: float, t1: float) -> np.ndarray:
        """The points x at time t0 where the motion has taken them at t1."""
        R0, c0 = self.pose(t0)
        R1, c1 = self.pose(t1)
        return c1 + (x - c0) @ (R1 @ R0.T).T

    def placed(self, shape, t: float) -> Transformed:
        """`shape` (given at t = 0) where it is at time t."""
        R, c = self.pose(t)
        return Transformed(shape, R, c - R @ self.c0)


class MovingSolids(Term):
    """Solids moved rigidly by prescribed functions of time:
    x(t) = c0 + d(t) + R(theta(t)) (X - c0), each wall particle carrying the rigid
    velocity of its closest surface point (see the module docstring)."""

    NAME = "moving_solids"
    PARAMS = {
        "motions": Param(
            None,
            _motions,
            "mapping solid name -> {velocity | displacement, angular_velocity | angle, centre}",
        ),
    }

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        labels = [s.label(k) for k, s in enumerate(scene.solids)]
        self.motions: dict[int, Motion] = {}
        for name, m in self.params["motions"].items():
            k = labels.index(name)
            lo, hi = scene.solids[k].shape.bounds()
            centre = 0.5 * (lo + hi) if np.isfinite(lo).all() and np.isfinite(hi).all() else lo * 0
            self.motions[k] = Motion(m, centre, scene.dim, name)
        self.shapes = {k: scene.solids[k].shape for k in self.motions}

    def bind(self, physics: Physics) -> None:
        """Refuse a motion that takes its solid out of the domain box before the end
        time (sampled at :data:`PATH_SAMPLES` times; periodic axes wrap, unchecked)."""
        sc = self.scene
        wrap = physics.periodic_axes(sc.dim)
        lo, hi = np.asarray(sc.lo, float), np.asarray(sc.hi, float)
        tol = 1e-9 * np.maximum(hi - lo, 1.0)
        for k, motion in self.motions.items():
            for t in np.linspace(0.0, sc.time.t_end, PATH_SAMPLES):
                b_lo, b_hi = motion.placed(self.shapes[k], float(t)).bounds()
                out = ~wrap & np.isfinite(b_lo) & np.isfinite(b_hi) & (
                    (b_lo < lo - tol) | (b_hi > hi + tol))
                if out.any():
                    raise InputError(
                        f"effect 'moving_solids': solid {motion.name!r} leaves the domain at "
                        f"t = {t:.4g} along {'xyz'[int(np.flatnonzero(out)[0])]} (its bounds "
                        f"{b_lo.round(4).tolist()} .. {b_hi.round(4).tolist()})"
                    )

    def _on(self, ps, k: int) -> np.ndarray:
        return (ps.kind == WALL) & (ps.wall == SOLID_BASE + k)

    def _face_velocity(self, k: int, x: np.ndarray, t: float) -> np.ndarray:
        """The solid's velocity at the surface points nearest x at time t: a wall
        particle's no-slip value is the wall's velocity on the face its ghost fit passes
        through (its own, deeper in a rotating body, would leave the fluid slipping)."""
        motion = self.motions[k]
        return motion.velocity(motion.placed(self.shapes[k], t).closest_point(x), t)

    def set_wall_velocity(self, ps: ParticleSet, t: float) -> None:
        """The moving solids' particles take their face's rigid velocity at t."""
        for k in self.motions:
            on = self._on(ps, k)
            if on.any():
                ps.v[on] = self._face_velocity(k, ps.x[on], t)

    def wall_velocity(self, ctx: StepContext) -> None:
        """Velocities at t + dt where the particles will be, their acceleration, and the
        displacement that places them there."""
        ps, t, dt = ctx.particles, ctx.t, ctx.dt
        for k, motion in self.motions.items():
            on = self._on(ps, k)
            if not on.any():
                continue
            x0 = ps.x[on]
            x1 = motion.carry(x0, t, t + dt)
            old = self._face_velocity(k, x0, t)
            new = self._face_velocity(k, x1, t + dt)
            ps.v[on] = new
            ctx.wall_acceleration[on] = (new - old) / dt
            ctx.wall_displacement[on] = x1 - x0

    def moved_solids(self) -> set[int]:
        """The indices of the scene's solids this term moves."""
        return set(self.motions)

    def solid_velocity(self, k: int, x: np.ndarray, t: float) -> np.ndarray | None:
        """Solid k's rigid velocity at points x at time t (None: this term does not move
        it)."""
        return self.motions[k].velocity(x, t) if k in self.motions else None

    def place_solids(self, solids: list[Solid], t: float) -> list[Solid]:
        """`solids` with the moving ones where they are at time t."""
        out = list(solids)
        for k, motion in self.motions.items():
            s = solids[k]
            out[k] = type(s)(motion.placed(s.shape, t), s.slip, s.name)
        return out


register(MovingSolids)
