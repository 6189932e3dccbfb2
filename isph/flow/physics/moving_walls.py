"""Walls with prescribed motion (a sliding lid, a piston)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ...geometry import SIDES
from ...particles import WALL
from .base import Param, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext


def _motions(value, scene) -> bool:
    if not isinstance(value, dict) or not value:
        return False
    for side, vel in value.items():
        if side not in scene.walls:
            return False
        if not callable(vel):
            v = np.asarray(vel, dtype=float)
            if v.shape != (scene.dim,) or not np.isfinite(v).all():
                return False
    return True


def _constant(vel) -> Callable[[float], np.ndarray]:
    v = np.asarray(vel, dtype=float)
    return lambda t: v


class MovingWalls(Term):
    """Wall particles of the named sides take the velocity U_side(t).

    ``velocity`` maps a side ("y+") to a constant vector or to a function of
    time.  The wall particles of that side (the layers behind it) carry U: it
    is the no-slip value of the viscous term and the wall data of the
    divergence constraint; the wall acceleration (U(t + dt) - U(t)) / dt enters
    the wall pressures (Adami's shift).  With ``move=True`` the wall particles
    are advected with U (a piston); a lid sliding along itself keeps its
    particles in place (default).
    """

    NAME = "moving_walls"
    PARAMS = {
        "velocity": Param(None, _motions, "mapping side -> velocity vector or callable(t)", "m/s"),
        "move": Param(False, lambda v, s: isinstance(v, bool), "advect the wall particles"),
    }

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        self.motions: dict[int, Callable[[float], np.ndarray]] = {}
        for side, vel in self.params["velocity"].items():
            self.motions[SIDES.index(side)] = vel if callable(vel) else _constant(vel)

    def set_wall_velocity(self, ps: ParticleSet, t: float) -> None:
        """Set v of the moving walls' particles to U(t)."""
        for side, f in self.motions.items():
            ps.v[(ps.kind == WALL) & (ps.wall == side)] = np.asarray(f(t), dtype=float)

    def wall_velocity(self, ctx: StepContext) -> None:
        """Set v of the moving walls' particles to U(t + dt); record their acceleration."""
        ps = ctx.particles
        for side, f in self.motions.items():
            on = (ps.kind == WALL) & (ps.wall == side)
            new = np.asarray(f(ctx.t + ctx.dt), dtype=float)
            old = np.asarray(f(ctx.t), dtype=float)
            ps.v[on] = new
            ctx.wall_acceleration[on] = (new - old) / ctx.dt
            if self.params["move"]:
                ctx.wall_displacement[on] = 0.5 * (new + old) * ctx.dt


register(MovingWalls)
