"""Which particles a step needs: the fluid and the wall particles in reach of it."""

from __future__ import annotations

import numpy as np

from ...kernels import get_kernel
from ...particles import FLUID, ParticleSet
from ..physics import Physics
from ..scene import Scene

__all__ = ["active_particles"]


def active_particles(ps: ParticleSet, scene: Scene, physics: Physics) -> np.ndarray:
    """The fluid and every wall particle with fluid in a neighbouring cell of edge
    kappa h (a superset of the walls in reach of the fluid's kernel supports).

    The cells with fluid are marked on a dense grid over the particles' bounding box
    (one cell of margin; a periodic axis wraps), dilated by one cell along each axis
    in turn (the 3^d block as d one-dimensional passes), and every wall particle
    reads its own cell.
    """
    fluid = ps.kind == FLUID
    if fluid.all():
        return fluid
    size = get_kernel(scene.kernel).support * scene.h
    cells = np.floor((ps.x - scene.lo) / size).astype(np.int64)
    periodic = physics.periodic_axes(scene.dim)
    counts = np.maximum(np.ceil((scene.hi - scene.lo) / size).astype(np.int64), 1)
    base = cells.min(axis=0) - 1
    cells = np.where(periodic, np.mod(cells, counts), cells - base)
    shape = np.where(periodic, counts, cells.max(axis=0) + 2)
    grid = np.zeros(tuple(shape), dtype=bool)
    grid[tuple(cells[fluid].T)] = True
    for a in range(scene.dim):  # the margin keeps the non-periodic rolls from wrapping
        grid = grid | np.roll(grid, 1, axis=a) | np.roll(grid, -1, axis=a)
    out = fluid.copy()
    out[~fluid] = grid[tuple(cells[~fluid].T)]
    return out
