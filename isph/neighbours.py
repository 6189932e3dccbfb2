"""Fixed-radius neighbour search: a numba cell-linked list returning CSR lists.

For particles with smoothing lengths h_i the pair (i, j) are neighbours when

    |x_i - x_j| < kappa * h_ij,    h_ij = (h_i + h_j) / 2,

which is symmetric in i and j.  Periodic axes use the minimum image.  The result
is a :class:`NeighbourList` in compressed-row form with column indices sorted
in every row and the particle itself included (its diagonal entry), so the
sparse matrices of :mod:`isph.poisson.laplacian` reuse ``indptr``/``indices``
as they are.

The search bins particles into cubic cells of edge >= kappa * max(h), sorts
them by cell (counting sort) and scans the 3^d surrounding cells twice: once to
count, once to fill.  Cost O(n) for bounded density.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .config import threads_for
from .errors import InputError
from .validation import as_field, as_points

__all__ = ["NeighbourList", "find_neighbours"]


@dataclass
class NeighbourList:
    """Neighbours of every particle in CSR form (self included, columns sorted).

    Attributes
    ----------
    indptr : ndarray of int64, shape (n + 1,)
        Row pointers: the neighbours of i are ``indices[indptr[i]:indptr[i+1]]``.
    indices : ndarray of int32, shape (nnz,)
        Column (neighbour) indices, ascending within each row.
    dx : ndarray, shape (nnz, d)
        Pair vectors x_i - x_j (minimum image on periodic axes).
    r : ndarray, shape (nnz,)
        Pair distances |x_i - x_j|.
    h : ndarray, shape (n,)
        Smoothing length of every particle; a pair uses h_ij = (h_i + h_j)/2.
    support : float
        kappa, the kernel support in units of h.
    """

    indptr: np.ndarray
    indices: np.ndarray
    dx: np.ndarray
    r: np.ndarray
    h: np.ndarray
    support: float

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.indptr.shape[0] - 1

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self.dx.shape[1]

    @property
    def nnz(self) -> int:
        """Number of stored pairs, self pairs included."""
        return self.indices.shape[0]

    def counts(self) -> np.ndarray:
        """Neighbours per particle, self excluded."""
        return np.diff(self.indptr) - 1

    def pair_h(self) -> np.ndarray:
        """Symmetrised smoothing length h_ij = (h_i + h_j)/2 of every stored pair."""
        return 0.5 * (np.repeat(self.h, np.diff(self.indptr)) + self.h[self.indices])

    def subset(self, mask: np.ndarray) -> tuple[NeighbourList, np.ndarray]:
        """The neighbour list among the particles of `mask`, renumbered 0..k-1.

        Pairs with both ends in the subset are kept, in order (so rows stay
        sorted).  Returns the new list and the original indices of its particles.
        """
        keep = np.asarray(mask, dtype=np.bool_)
        idx = np.flatnonzero(keep)
        new_id = np.full(self.n, -1, dtype=np.int64)
        new_id[idx] = np.arange(idx.size)
        threads_for(self.n)
        indptr = np.zeros(idx.size + 1, dtype=np.int64)
        _subset_count(self.indptr, self.indices, idx, new_id, indptr)
        np.cumsum(indptr, out=indptr)
        indices = np.empty(indptr[-1], dtype=np.int32)
        dx = np.empty((indptr[-1], self.dim))
        r = np.empty(indptr[-1])
        _subset_fill(
            self.indptr, self.indices, self.dx, self.r, idx, new_id, indptr, indices, dx, r
        )
        return NeighbourList(indptr, indices, dx, r, self.h[idx], self.support), idx

    def rows(self) -> np.ndarray:
        """Row index of every stored pair, shape (nnz,)."""
        return np.repeat(np.arange(self.n, dtype=np.int32), np.diff(self.indptr))


def find_neighbours(
    points: np.ndarray,
    h: float | np.ndarray,
    *,
    support: float = 2.0,
    periodic: Sequence[bool] | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
) -> NeighbourList:
    """Find all pairs closer than ``support * (h_i + h_j) / 2``.

    Parameters
    ----------
    points : array_like, shape (n, d)
        Positions, d = 1, 2 or 3.
    h : float or array_like, shape (n,)
        Smoothing length(s), > 0.
    support : float
        Kernel support kappa (2 for the quartic kernel).
    periodic : sequence of bool, optional
        Which axes wrap around; these need `box`.
    box : (lo, hi), optional
        Domain bounds; required on periodic axes, where every particle must lie
        in ``[lo, hi)`` and ``hi - lo`` must be at least 3 * kappa * max(h).

    Returns
    -------
    NeighbourList
    """
    x = as_points(points)
    n, d = x.shape
    hh = as_field(h, n, "h", positive=True)
    if not (np.isfinite(support) and support > 0):
        raise InputError(f"support must be a positive number; got {support!r}")
    per = np.zeros(d, dtype=np.bool_) if periodic is None else np.asarray(periodic, dtype=np.bool_)
    if per.shape != (d,):
        raise InputError(f"periodic must have one flag per axis ({d}); got {periodic!r}")
    threads_for(n)
    rc = support * float(hh.max())
    lo = x.min(axis=0)
    length = np.zeros(d)
    if per.any():
        if box is None:
            raise InputError("box=(lo, hi) is required when an axis is periodic")
        blo, bhi = _check_box(box, d, per)
        for a in np.flatnonzero(per):
            length[a] = bhi[a] - blo[a]
            if length[a] < 3.0 * rc:
                raise InputError(
                    f"box: periodic axis {a} has length {length[a]:g}, less than "
                    f"3 * support * max(h) = {3 * rc:g}"
                )
            if x[:, a].min() < blo[a] or x[:, a].max() >= bhi[a]:
                raise InputError(
                    f"points: on periodic axis {a} every particle must lie in [lo, hi)"
                )
            lo[a] = blo[a]
    extent = x.max(axis=0) - lo
    csize = np.full(d, rc)
    ncell = _cell_counts(extent, length, csize, per)
    while float(np.prod(ncell)) > 4.0 * n + 1e6:
        # sparse cloud with a small h: larger cells keep memory O(n)
        csize *= 2.0
        ncell = _cell_counts(extent, length, csize, per)
    for a in np.flatnonzero(per):
        # periodic cells tile the box exactly and are never smaller than rc
        while ncell[a] > 3 and length[a] / ncell[a] < rc:
            ncell[a] -= 1
        csize[a] = length[a] / ncell[a]
    ncell = ncell.astype(np.int64)
    cell_start, order = _bin(x, lo, csize, ncell)
    xs = np.ascontiguousarray(x[order])  # cell-sorted copies: neighbours are close in memory
    hs = hh[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    unsorted = np.empty(0, dtype=np.int32)
    _scan(xs, hs, order, support, per, length, ncell, cell_start, indptr, unsorted, False)
    np.cumsum(indptr, out=indptr)
    unsorted = np.empty(indptr[-1], dtype=np.int32)
    _scan(xs, hs, order, support, per, length, ncell, cell_start, indptr, unsorted, True)
    indices = _transpose_pattern(indptr, unsorted)
    del unsorted
    dx = np.empty((indptr[-1], d))
    r = np.empty(indptr[-1])
    _measure(x, per, length, indptr, indices, dx, r)
    return NeighbourList(indptr, indices, dx, r, hh, float(support))


def _cell_counts(extent, length, csize, per):
    """Cells per axis, as floats (huge extent/h ratios must not overflow int64).

    A periodic axis has at least 3 cells, so the -1/0/+1 offsets visit distinct
    cells; with exactly 3 every cell neighbours every other, so none is missed.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        periodic = np.maximum(np.floor(length / csize), 3.0)
        counts = np.where(per, periodic, np.floor(extent / csize) + 1.0)
    # a cloud spread over 1e300 cells still gets finite counts (then the cap coarsens them)
    return np.nan_to_num(counts, nan=1.0, posinf=2.0**40).clip(1.0, 2.0**40)


def _check_box(box, d: int, per: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    try:
        blo = np.asarray(box[0], dtype=np.float64)
        bhi = np.asarray(box[1], dtype=np.float64)
    except (TypeError, ValueError, IndexError) as exc:
        raise InputError(f"box must be (lo, hi) with {d} numbers each; got {box!r}") from exc
    if blo.shape != (d,) or bhi.shape != (d,):
        raise InputError(f"box must be (lo, hi) with {d} numbers each; got {box!r}")
    if not (np.isfinite(blo[per]).all() and np.isfinite(bhi[per]).all()):
        raise InputError(f"box must be finite on the periodic axes; got {box!r}")
    return blo, bhi


@njit(cache=True)
def _bin(x, lo, csize, ncell):
    """Counting sort of particles by cell: (cell_start, cell_particles)."""
    n, d = x.shape
    total = 1
    for a in range(d):
        total *= ncell[a]
    cell_of = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = 0
        for a in range(d):
            k = int((x[i, a] - lo[a]) / csize[a])
            c = c * ncell[a] + min(max(k, 0), ncell[a] - 1)
        cell_of[i] = c
    cell_start = np.zeros(total + 1, dtype=np.int64)
    for i in range(n):
        cell_start[cell_of[i] + 1] += 1
    for c in range(total):
        cell_start[c + 1] += cell_start[c]
    cursor = cell_start[:-1].copy()
    cell_particles = np.empty(n, dtype=np.int64)
    for i in range(n):
        cell_particles[cursor[cell_of[i]]] = i
        cursor[cell_of[i]] += 1
    return cell_start, cell_particles


@njit(cache=True, inline="always")
def _neighbour_cell(c, offset_code, ncell, per):
    """Linear index of the cell at (cell c) + offset, offset in {-1,0,1}^d; -1 if outside."""
    out = 0
    stride = 1
    code = offset_code
    for a in range(ncell.shape[0] - 1, -1, -1):
        k = c % ncell[a] + code % 3 - 1
        c //= ncell[a]
        code //= 3
        if per[a]:
            k %= ncell[a]
        elif k < 0 or k >= ncell[a]:
            return -1
        out += k * stride
        stride *= ncell[a]
    return out


@njit(cache=True, inline="always")
def _separation(x, i, j, a, per, length):
    t = x[i, a] - x[j, a]
    if per[a]:
        t -= length[a] * np.rint(t / length[a])
    return t


@njit(cache=True, parallel=True)
def _scan(xs, hs, order, support, per, length, ncell, cell_start, indptr, indices, fill):
    """Visit candidate pairs cell by cell on the cell-sorted copies ``xs``, ``hs``.

    ``fill`` false: count the neighbours of particle i into ``indptr[i + 1]``.
    ``fill`` true: write them, unsorted, into ``indices[indptr[i]:indptr[i + 1]]``.
    Each row belongs to one cell, so parallel cells never write the same row.
    """
    d = xs.shape[1]
    noff = 3**d
    for cu in prange(cell_start.shape[0] - 1):
        c = np.int64(cu)  # prange indices are unsigned; keep cell arithmetic signed
        if cell_start[c] == cell_start[c + 1]:
            continue
        near = np.empty(noff, dtype=np.int64)  # the surrounding cells, decoded once per cell
        k = 0
        for o in range(noff):
            c2 = _neighbour_cell(c, o, ncell, per)
            if c2 >= 0:
                near[k] = c2
                k += 1
        for si in range(cell_start[c], cell_start[c + 1]):
            i = order[si]
            m = indptr[i] if fill else 0
            for q in range(k):
                c2 = near[q]
                for sj in range(cell_start[c2], cell_start[c2 + 1]):
                    rc = 0.5 * support * (hs[si] + hs[sj])
                    r2 = 0.0
                    for a in range(d):
                        t = _separation(xs, si, sj, a, per, length)
                        r2 += t * t
                    if r2 < rc * rc:
                        if fill:
                            indices[m] = order[sj]
                        m += 1
            if not fill:
                indptr[i + 1] = m


@njit(cache=True)
def _transpose_pattern(indptr, indices):
    """Column-sorted copy of a symmetric CSR pattern.

    Writing row i's entry into row j, for i ascending, fills every row in
    ascending order: a CSR transpose, equal to the pattern because pairs are
    symmetric.
    """
    n = indptr.shape[0] - 1
    cursor = indptr[:-1].copy()
    out = np.empty_like(indices)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            out[cursor[j]] = i
            cursor[j] += 1
    return out


@njit(cache=True, parallel=True)
def _measure(x, per, length, indptr, indices, dx, r):
    """Pair vectors and distances of every stored pair."""
    d = x.shape[1]
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            r2 = 0.0
            for a in range(d):
                t = _separation(x, i, j, a, per, length)
                dx[p, a] = t
                r2 += t * t
            r[p] = np.sqrt(r2)


@njit(cache=True, parallel=True)
def _subset_count(indptr, indices, idx, new_id, out):
    for k in prange(idx.size):
        i = idx[k]
        m = 0
        for p in range(indptr[i], indptr[i + 1]):
            if new_id[indices[p]] >= 0:
                m += 1
        out[k + 1] = m


@njit(cache=True, parallel=True)
def _subset_fill(indptr, indices, dx, r, idx, new_id, out_ptr, out_idx, out_dx, out_r):
    d = dx.shape[1]
    for k in prange(idx.size):
        i = idx[k]
        q = out_ptr[k]
        for p in range(indptr[i], indptr[i + 1]):
            j = new_id[indices[p]]
            if j >= 0:
                out_idx[q] = j
                out_r[q] = r[p]
                for a in range(d):
                    out_dx[q, a] = dx[p, a]
                q += 1
