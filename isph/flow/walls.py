"""Keep fluid particles inside the walls of the domain box and out of the solids.

Wall particles impose no-slip and the pressure condition, but nothing stops a
Lagrangian fluid particle that a first-order step carries across a wall line
(a fast layer under a lid running into the far wall, a particle pulled into
a corner singularity).  Walls in isph are faces of the domain box, so the
remedy is exact and cheap: after each advection (to the pressure positions
x^{n+1}) a fluid coordinate is held at least ``min_gap`` from every wall face
(the face lies half a spacing inside the wall's innermost particle layer, so
moving walls are followed), and a particle held back loses its velocity into
the wall.  The initial gap is dx/2; the default ``min_gap`` is dx/4.  Solids of any
shape (:mod:`isph.flow.solids`) are held off the same way along their normal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry import SIDES, side_axis
from ..particles import FLUID, WALL, ParticleSet
from .solids import SOLID_BASE, Solid

__all__ = [
    "SlipReflections",
    "ghost_velocities",
    "keep_inside",
    "mirror_offsets",
    "slip_reflections",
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


def inside_walls(
    ps: ParticleSet, walls: tuple[str, ...], dx: float, solids: Sequence[Solid] = ()
) -> dict[str, np.ndarray]:
    """The fluid particles on the wall side of each wall face or inside each solid
    (side or solid label -> indices; only those with some)."""
    fluid = np.flatnonzero(ps.kind == FLUID)
    out = {}
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        inside = fluid[sgn * (ps.x[fluid, a] - face) > 0.0]
        if inside.size:
            out[f"{side} wall"] = inside
    for k, solid in enumerate(solids):
        inside = fluid[solid.shape.signed_distance(ps.x[fluid]) < 0.0]
        if inside.size:
            out[solid.label(k)] = inside
    return out


def mirror_offsets(
    ps: ParticleSet, walls: tuple[str, ...], dx: float, solids: Sequence[Solid] = ()
) -> np.ndarray:
    """x_m - x_b for every wall particle b: its mirror image through every wall face it
    lies beyond (two faces for a corner block: the point reflection through the edge),
    or through its solid's closest surface point x_s (x_m = 2 x_s - x_b)."""
    out = np.zeros_like(ps.x)
    wall = ps.kind == WALL
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        beyond = wall & (sgn * (ps.x[:, a] - face) > 0)
        out[beyond, a] = 2.0 * (face - ps.x[beyond, a])
    for k, solid in enumerate(solids):
        on = np.flatnonzero(wall & (ps.wall == SOLID_BASE + k))
        if on.size:
            out[on] = 2.0 * (solid.shape.closest_point(ps.x[on]) - ps.x[on])
    return out


@dataclass(frozen=True)
class SlipReflections:
    """The free-slip wall particles and their reflections H (k, d, d): the ghost velocity
    of row ``rows[k]`` is u_b = H_k u(x_m) + (I - H_k) u_wall."""

    rows: np.ndarray
    reflect: np.ndarray

    def mask(self, n: int) -> np.ndarray:
        """The free-slip rows as a boolean (n,)."""
        out = np.zeros(n, dtype=bool)
        out[self.rows] = True
        return out


def slip_reflections(
    ps: ParticleSet,
    walls: tuple[str, ...],
    free_slip: tuple[str, ...],
    dx: float,
    solids: Sequence[Solid] = (),
) -> SlipReflections | None:
    """The reflections of the free-slip wall particles (None without one).

    A free-slip wall carries no shear stress: the velocity continued through it keeps
    its tangential part and mirrors its normal part about the wall's,
    u_b = u(x_m) - 2 ((u(x_m) - u_w) . n) n, with x_m the particle's mirror point
    (:func:`mirror_offsets`): exact for a field whose tangential part has zero normal
    derivative and whose normal part is linear through u_w . n at the face.  A box
    particle beyond several faces (a corner block) is reflected in each (H = I - 2 sum
    e_a e_a^T over those axes), and is free-slip only if every one of them is; a
    solid's particle in its surface normal n (H = I - 2 n n^T).
    """
    slipping = [k for k, solid in enumerate(solids) if solid.slip == "free_slip"]
    if not free_slip and not slipping:
        return None  # every step of every walled scene asks: nothing built for no-slip
    n, d = ps.x.shape
    wall = ps.kind == WALL
    free = np.zeros(n, dtype=bool)
    axes = np.zeros((n, d), dtype=bool)
    fixed = np.zeros(n, dtype=bool)  # beyond a no-slip face
    for side, face in wall_faces(ps, walls, dx).items():
        a, sgn = side_axis(side)
        beyond = wall & (sgn * (ps.x[:, a] - face) > 0)
        axes[beyond, a] = True
        if side in free_slip:
            free |= beyond
        else:
            fixed |= beyond
    free &= ~fixed
    on_solid = [np.flatnonzero(wall & (ps.wall == SOLID_BASE + k)) for k in slipping]
    for on in on_solid:
        free[on] = True
    rows = np.flatnonzero(free)
    if rows.size == 0:
        return None
    H = np.tile(np.eye(d), (rows.size, 1, 1))
    for a in range(d):
        H[axes[rows, a], a, a] = -1.0
    at = np.full(n, -1, dtype=np.int64)
    at[rows] = np.arange(rows.size)
    for k, on in zip(slipping, on_solid, strict=True):
        normal = solids[k].shape.query(ps.x[on]).normal
        H[at[on]] = np.eye(d) - 2.0 * normal[:, :, None] * normal[:, None, :]
    return SlipReflections(rows, H)


def keep_inside(
    ps: ParticleSet,
    walls: tuple[str, ...],
    dx: float,
    min_gap: float,
    solids: Sequence[Solid] = (),
) -> int:
    """Clamp fluid particles to `min_gap` inside the wall faces and outside the solids
    (along the solid's normal), in place; a clamped particle's velocity into the wall
    is removed.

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
    f = np.flatnonzero(fluid) if solids else np.zeros(0, dtype=np.int64)
    for solid in solids:
        q = solid.shape.query(ps.x[f])
        close = q.distance < min_gap
        if close.any():
            i, n = f[close], q.normal[close]
            ps.x[i] += (min_gap - q.distance[close])[:, None] * n
            vn = (ps.v[i] * n).sum(axis=1)
            ps.v[i] -= np.minimum(vn, 0.0)[:, None] * n
            moved[i] = True
    return int(moved.sum())


def ghost_velocities(
    u: np.ndarray,
    ghost: sp.spmatrix,
    wall_weight: np.ndarray,
    wall: np.ndarray,
    slip: SlipReflections | None = None,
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

    Free-slip rows (`slip`, :func:`slip_reflections`) hold the unconstrained fit at
    their mirror point x_m instead: u_b = H (ghost u_F)_b + (I - H) u_wall.
    """
    out = np.array(u, dtype=np.float64)
    seen = ghost @ np.where(wall[:, None], 0.0, u)
    reached = wall & (np.diff(ghost.tocsr().indptr) > 0)
    out[reached] = seen[reached] + wall_weight[reached, None] * u[reached]
    if slip is not None:
        on = reached[slip.rows]
        rows, uw = slip.rows[on], u[slip.rows[on]]
        out[rows] = uw + np.einsum("kab,kb->ka", slip.reflect[on], seen[rows] - uw)
    return out
