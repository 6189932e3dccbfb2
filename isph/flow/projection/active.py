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
    kappa h (a superset of the walls in reach of the fluid's kernel supports)."""
    fluid = ps.kind == FLUID
    if fluid.all():
        return fluid
    size = get_kernel(scene.kernel).support * scene.h
    cells = np.floor((ps.x - scene.lo) / size).astype(np.int64)
    periodic = physics.periodic_axes(scene.dim)
    counts = np.maximum(np.ceil((scene.hi - scene.lo) / size).astype(np.int64), 1)
    span = cells.max(axis=0) - cells.min(axis=0) + 3
    base = cells.min(axis=0) - 1

    def key(c: np.ndarray) -> np.ndarray:
        c = np.where(periodic, np.mod(c, counts), c) - np.where(periodic, 0, base)
        k = np.zeros(c.shape[0], dtype=np.int64)
        for a in range(c.shape[1]):
            k = k * (span[a] + counts[a]) + c[:, a]
        return k

    near = [key(cells[fluid] + np.array(o)) for o in np.ndindex(*(3,) * scene.dim)]
    occupied = np.unique(np.concatenate(near) if near else np.zeros(0, np.int64))
    out = fluid.copy()
    wall = ~fluid
    out[wall] = np.isin(key(cells[wall] + 1), occupied)
    return out
