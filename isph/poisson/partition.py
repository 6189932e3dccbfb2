"""Spatial partition of the particles over P ranks, and each rank's halo.

The particles are ordered along a Morton (Z-order) space-filling curve [1]_ and
the order is cut into P contiguous blocks of n/P particles (sizes differing by
at most one): rank r owns block r, and the position of a particle in that
order is its global row in the distributed matrix.  Morton blocks are compact
(in 2D at P = 2 and 4 they are the halves and quarters of the bounding box),
so the halo, the particles of other ranks within the kernel support of a
rank's own, grows like the blocks' surface.

A rank finds its halo without communication, since every rank holds every
position (the input of :func:`isph.poisson.solve_poisson`): the particles in
its block's bounding box grown by the largest support, then the neighbour
search among those, then the neighbours of its own particles.

References
----------
.. [1] G. M. Morton, "A computer oriented geodetic data base and a new
   technique in file sequencing", IBM technical report (1966); M. S. Warren,
   J. K. Salmon, "A parallel hashed oct-tree N-body algorithm",
   Supercomputing '93 (1993) 12-21 (space-filling-curve domain decomposition).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import InputError
from ..neighbours import NeighbourList, find_neighbours

__all__ = [
    "LocalParticles",
    "Partition",
    "block_bounds",
    "local_particles",
    "morton_codes",
    "partition",
]

#: bits per axis of the Morton code (3 x 21 = 63 bits fit an unsigned 64-bit integer)
BITS = 21


def morton_codes(points: np.ndarray) -> np.ndarray:
    """Morton code of each point: its cell on a 2^21 grid over the bounding box,
    the bits of the cell's coordinates interleaved (axis 0 least significant)."""
    x = np.asarray(points, dtype=np.float64)
    n = x.shape[0]
    lo = x.min(axis=0)
    extent = x.max(axis=0) - lo
    extent[extent == 0.0] = 1.0
    top = np.uint64(2**BITS - 1)
    cells = np.minimum(((x - lo) / extent * float(top)).astype(np.uint64), top)
    code = np.zeros(n, dtype=np.uint64)
    _interleave(cells, BITS, code)
    return code


@njit(cache=True)
def _interleave(cells, bits, code):  # pragma: no cover - numba
    n, d = cells.shape
    one = np.uint64(1)
    for i in range(n):
        c = np.uint64(0)
        for bit in range(bits):
            for a in range(d):
                c |= ((cells[i, a] >> np.uint64(bit)) & one) << np.uint64(bit * d + a)
        code[i] = c


@dataclass
class Partition:
    """Which rank owns which particles.

    Attributes
    ----------
    order : ndarray (n,)
        Caller's index of the particle in each global position (Morton order).
    bounds : ndarray (P + 1,)
        Rank r owns the global positions ``bounds[r]:bounds[r + 1]``.
    """

    order: np.ndarray
    bounds: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """Global position of each particle (the inverse of `order`)."""
        out = np.empty_like(self.order)
        out[self.order] = np.arange(self.order.size)
        return out

    def owned(self, rank: int) -> np.ndarray:
        """Caller's indices of rank's particles, in global order."""
        return self.order[self.bounds[rank] : self.bounds[rank + 1]]


def block_bounds(n: int, parts: int) -> np.ndarray:
    """Bounds of `parts` contiguous blocks of n items, sizes differing by at most one."""
    return (np.arange(parts + 1, dtype=np.int64) * n) // parts


def partition(points: np.ndarray, parts: int) -> Partition:
    """Morton order of `points` cut into `parts` blocks of equal size (+-1); the
    caller's order for one block."""
    n = points.shape[0]
    if not (isinstance(parts, int | np.integer) and 1 <= parts <= n):
        raise InputError(
            f"parts must be an integer in [1, n = {n}] (a block per rank); got {parts!r}"
        )
    # one block needs no curve: the caller's order keeps the one-process matrix as it is
    order = np.arange(n) if parts == 1 else np.argsort(morton_codes(points), kind="stable")
    return Partition(order, block_bounds(n, parts))


def _in_reach(x, lo, hi, radius, periodic, box) -> np.ndarray:
    """Points within `radius` of the box [lo, hi] on every axis (wrapping periodic axes)."""
    inside = np.ones(x.shape[0], dtype=bool)
    for a in range(x.shape[1]):
        t = x[:, a]
        if periodic is not None and periodic[a]:
            length = box[1][a] - box[0][a]
            if hi[a] - lo[a] + 2 * radius >= length:
                continue
            start = lo[a] - radius
            t = start + np.mod(t - start, length)
        inside &= (t >= lo[a] - radius) & (t <= hi[a] + radius)
    return inside


@dataclass
class LocalParticles:
    """A rank's own particles and its halo.

    Attributes
    ----------
    neighbours : NeighbourList
        Among the local particles (own and halo); the rows of own particles
        are complete, those of halo particles hold only their local neighbours.
    ids : ndarray
        Caller's index of each local particle (ascending).
    rows : ndarray
        Local index of each own particle, in global order.
    """

    neighbours: NeighbourList
    ids: np.ndarray
    rows: np.ndarray

    @property
    def halo(self) -> np.ndarray:
        """Mask of the local particles that another rank owns."""
        out = np.ones(self.ids.size, dtype=bool)
        out[self.rows] = False
        return out


def local_particles(
    points: np.ndarray,
    h: np.ndarray,
    support: float,
    owned: np.ndarray,
    periodic: Sequence[bool] | None = None,
    box: tuple | None = None,
) -> LocalParticles:
    """The particles `owned` (caller's indices, global order) and their halo.

    The neighbour rows of own particles equal those of the global search
    (:func:`isph.neighbours.find_neighbours` on all points): same pairs, in
    the caller's index order.
    """
    if owned.size == points.shape[0]:  # one rank owns everything: no halo
        nl = find_neighbours(points, h, support=support, periodic=periodic, box=box)
        return LocalParticles(nl, np.arange(owned.size), np.argsort(owned, kind="stable"))
    radius = support * float(h.max())
    x_own = points[owned]
    near = np.flatnonzero(
        _in_reach(points, x_own.min(axis=0), x_own.max(axis=0), radius, periodic, box)
    )
    nl = find_neighbours(points[near], h[near], support=support, periodic=periodic, box=box)
    own = np.zeros(points.shape[0], dtype=bool)
    own[owned] = True
    own_near = own[near]
    keep = own_near.copy()
    keep[nl.indices[own_near[nl.rows()]]] = True
    local, idx = (nl, np.arange(near.size)) if keep.all() else nl.subset(keep)
    ids = near[idx]
    return LocalParticles(local, ids, np.searchsorted(ids, owned))
