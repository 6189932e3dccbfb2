"""Keep fluid particles inside the walls of the domain box.

Wall particles impose no-slip and the pressure condition, but nothing stops a
Lagrangian fluid particle that a first-order step carries across a wall line
(a fast layer under a lid running into the far wall, a particle pulled into
a corner singularity).  Walls in isph are faces of the domain box, so the
remedy is exact and cheap: after each advection (to the pressure positions
x^{n+1}) a fluid coordinate is held at least ``min_gap`` from every wall face
(the face lies half a spacing inside the wall's innermost particle layer, so
moving walls are followed), and a particle held back loses its velocity into
the wall.  The initial gap is dx/2; the default ``min_gap`` is dx/4.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import SIDES, side_axis
from ..particles import FLUID, WALL, ParticleSet

__all__ = [
    "ghost_velocities",
    "keep_inside",
    "mirror_offsets",
    "wall_faces",
]


def wall_faces(ps: ParticleSet, walls: tuple[str, ...], dx: float) -> dict[str, float]:
    """Position of every wall face: half a spacing inside its innermost particle layer."""
    faces = {}
    for side in walls:
        on = (ps.kind == WALL) & (ps.wall == SIDES.index(side))
        if on.any():
            a, sgn = side_axis(side)
            inner = ps.x[on, a].max() if sgn < 0 else ps.x[on, a].min()
            faces[side] = float(inner) - sgn * 0.5 * dx
    return faces


def inside_walls(ps: ParticleSet, walls: tuple[str, ...], dx: float) -> dict[str, np.ndarray]:
    """The fluid particles on the wall side of each wall face (side -> indices; only
    sides with some)."""
    fluid = np.flatnonzero(ps.kind == FLUID)
    out = {}
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        inside = fluid[sgn * (ps.x[fluid, a] - face) > 0.0]
        if inside.size:
            out[side] = inside
    return out


def mirror_offsets(ps: ParticleSet, walls: tuple[str, ...], dx: float) -> np.ndarray:
    """x_m - x_b for every wall particle b: its mirror image through every wall face it
    lies beyond (two faces for a corner block: the point reflection through the edge)."""
    out = np.zeros_like(ps.x)
    wall = ps.kind == WALL
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        beyond = wall & (sgn * (ps.x[:, a] - face) > 0)
        out[beyond, a] = 2.0 * (face - ps.x[beyond, a])
    return out


def keep_inside(ps: ParticleSet, walls: tuple[str, ...], dx: float, min_gap: float) -> int:
    """Clamp fluid particles to `min_gap` inside the wall faces (in place).

    Returns the number of particles moved.
    """
    fluid = ps.fluid
    moved = np.zeros(ps.n, dtype=bool)
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        limit = face - sgn * min_gap
        out = fluid & (sgn * (ps.x[:, a] - limit) > 0)
        if out.any():
            ps.x[out, a] = limit
            into = out & (sgn * ps.v[:, a] > 0)
            ps.v[into, a] = 0.0
            moved |= out
    return int(moved.sum())


def ghost_velocities(
    u: np.ndarray, ghost: sp.spmatrix, wall_weight: np.ndarray, wall: np.ndarray
) -> np.ndarray:
    """`u` with every wall particle's entry (its wall's velocity u_wall) replaced by the
    no-slip ghost velocity

        u_b = (ghost u_F)_b + wall_weight_b u_wall,

    the quadratic least-squares fit of the fluid velocities around b that passes
    through u_wall on the wall face, evaluated at b
    (:attr:`isph.flow.projection.pressure_space.PressureSpace.ghost`).  A viscous term
    or a gradient that reads wall particles then sees the fluid's profile continued
    through the face with the wall's velocity on it.  Adami, Hu & Adams (2012), J.
    Comput. Phys. 231:7057, eq. (23), mirror instead, u_b = 2 u_wall - (Shepard
    average of the fluid): exact for a linear profile only, it left 2 % of u_max of
    slip beside the walls of a steady Poiseuille flow (nx 10), which this is exact
    for.  A wall particle with no fluid in reach keeps u_wall.
    """
    out = np.array(u, dtype=np.float64)
    seen = ghost @ np.where(wall[:, None], 0.0, u)
    reached = wall & (np.diff(ghost.tocsr().indptr) > 0)
    out[reached] = seen[reached] + wall_weight[reached, None] * u[reached]
    return out
