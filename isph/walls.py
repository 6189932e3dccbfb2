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

from .geometry import SIDES, side_axis
from .particles import WALL, ParticleSet

__all__ = ["keep_inside"]


def keep_inside(ps: ParticleSet, walls: tuple[str, ...], dx: float, min_gap: float) -> int:
    """Clamp fluid particles to `min_gap` inside the wall faces (in place).

    Returns the number of particles moved.
    """
    fluid = ps.fluid
    moved = np.zeros(ps.n, dtype=bool)
    for side in walls:
        k = SIDES.index(side)
        on = (ps.kind == WALL) & (ps.wall == k)
        if not on.any():
            continue
        a, sgn = side_axis(side)
        face = float(ps.x[on, a].max() if sgn < 0 else ps.x[on, a].min()) - sgn * 0.5 * dx
        limit = face - sgn * min_gap
        out = fluid & (sgn * (ps.x[:, a] - limit) > 0)
        if out.any():
            ps.x[out, a] = limit
            into = out & (sgn * ps.v[:, a] > 0)
            ps.v[into, a] = 0.0
            moved |= out
    return int(moved.sum())
