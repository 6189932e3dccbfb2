"""Fixed-radius neighbour search: a numba cell-linked list returning CSR lists.

For particles with smoothing lengths h_i the pair (i, j) are neighbours when

    |x_i - x_j| < kappa * h_ij,    h_ij = (h_i + h_j) / 2,

which is symmetric in i and j.  Periodic axes use the minimum image.  The result
is a :class:`NeighbourList` in compressed-row form with column indices sorted
in every row and the particle itself included (its diagonal entry), so the
sparse matrices of :mod:`isph.poisson.laplacian` reuse ``indptr``/``indices``
as they are.

The search bins particles into cells of edge >= kappa * max(h) / span (span per
axis, see ``_SPAN``), sorts them by cell (counting sort, last axis fastest) and
scans the surrounding cells twice: once to count, once to fill.  The cells along
the last axis are contiguous in the sorted order, so a particle scans
(2 span + 1)^(d-1) runs of particles rather than (2 span + 1)^d cells, and the
thin cells along that axis trim the candidates to 3 x 3 x 2.25 rc^3 in 3D
(27 rc^3 with plain cells of edge rc).  Cost O(n) for bounded density.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .arguments import as_field, as_points
from .config import threads_for
from .errors import InputError

__all__ = ["NeighbourList", "bin_offsets", "find_neighbours"]

#: cells per cut-off radius rc on each axis, by dimension.  The last axis is cut
#: into rc/4 cells (its run stays one contiguous range, 2.25 rc long instead of
#: 3 rc); thinner cells on the other axes mean more, shorter runs, which measured
#: slower (2D and 3D, n = 2.5e3 .. 1e6); rc/2 .. rc/8 on the last axis measured
#: within 5 per cent of rc/4.
_SPAN = {1: (4,), 2: (1, 4), 3: (1, 1, 4)}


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
        idx, new_id, indptr = self.subset_pattern(mask)
        indices = np.empty(indptr[-1], dtype=np.int32)
        dx = np.empty((indptr[-1], self.dim))
        r = np.empty(indptr[-1])
        _subset_fill(
            self.indptr, self.indices, self.dx, self.r, idx, new_id, indptr, indices, dx, r
        )
        return NeighbourList(indptr, indices, dx, r, self.h[idx], self.support), idx

    def subset_pattern(self, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(idx, new_id, indptr) of :meth:`subset`: the particles of `mask`, every
        particle's index among them (-1 outside), and the subset list's row pointer."""
        idx = np.flatnonzero(np.asarray(mask, dtype=np.bool_))
        new_id = np.full(self.n, -1, dtype=np.int64)
        new_id[idx] = np.arange(idx.size)
        threads_for(self.n)
        indptr = np.zeros(idx.size + 1, dtype=np.int64)
        _subset_count(self.indptr, self.indices, idx, new_id, indptr)
        np.cumsum(indptr, out=indptr)
        return idx, new_id, indptr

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
    apart: np.ndarray | None = None,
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
    apart : array_like of bool, shape (n,), optional
        Particles whose pairs with one another are not listed (their self pairs
        are): a scene's wall particles, whose mutual pairs no operator of the step
        reads (a quarter of the active pairs of a 3D tank: 7.2e6 -> 5.5e6 at 64,000
        fluid particles), so neither their memory nor the passes over them are paid.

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
    lo, hi = _bounds(x)  # numba: numpy's axis-0 reductions of (n, d) are slow on small n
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
            if lo[a] < blo[a] or hi[a] >= bhi[a]:
                raise InputError(
                    f"points: on periodic axis {a} every particle must lie in [lo, hi)"
                )
            lo[a] = blo[a]
    extent = hi - lo
    span = np.array(_SPAN[d], dtype=np.int64)
    csize = rc / span
    ncell = _cell_counts(extent, length, csize, per, span)
    while float(np.prod(ncell)) > 4.0 * n + 1e6:
        # sparse cloud with a small h: larger cells keep memory O(n)
        csize *= 2.0
        ncell = _cell_counts(extent, length, csize, per, span)
    for a in np.flatnonzero(per):
        # periodic cells tile the box exactly and are never smaller than rc / span
        while ncell[a] > 2 * span[a] + 1 and length[a] / ncell[a] < rc / span[a]:
            ncell[a] -= 1
        csize[a] = length[a] / ncell[a]
    ncell = ncell.astype(np.int64)
    cell_start, order, xt, hs = _bin(x, hh, lo, csize, ncell)
    uniform = bool(hh.min() == hh.max())
    indptr = np.zeros(n + 1, dtype=np.int64)
    unsorted = np.empty(0, dtype=np.int32)
    args = (xt, hs, order, support, uniform, per, length, ncell, span, cell_start, indptr)
    _scan(*args, unsorted, False)
    np.cumsum(indptr, out=indptr)
    unsorted = np.empty(indptr[-1], dtype=np.int32)
    _scan(*args, unsorted, True)
    indices = _transpose_pattern(indptr, unsorted)
    del unsorted
    if apart is not None:
        mask = np.asarray(apart, dtype=np.bool_)
        if mask.shape != (n,):
            raise InputError(f"apart must have one flag per point ({n}); got shape {mask.shape}")
        if mask.any():
            indptr, indices = _drop_pairs(indptr, indices, mask)
    dx = np.empty((indptr[-1], d))
    r = np.empty(indptr[-1])
    _measure(x, per, length, indptr, indices, dx, r)
    return NeighbourList(indptr, indices, dx, r, hh, float(support))


def _cell_counts(extent, length, csize, per, span):
    """Cells per axis, as floats (huge extent/h ratios must not overflow int64).

    A periodic axis has at least 2 span + 1 cells, so the -span..span offsets visit
    distinct cells; with exactly that many every cell neighbours every other, so
    none is missed.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        periodic = np.maximum(np.floor(length / csize), 2.0 * span + 1.0)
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
def _bounds(x):
    """Per-axis minimum and maximum of the points."""
    n, d = x.shape
    lo = x[0].copy()
    hi = x[0].copy()
    for i in range(1, n):
        for a in range(d):
            lo[a] = min(lo[a], x[i, a])
            hi[a] = max(hi[a], x[i, a])
    return lo, hi


@njit(cache=True)
def bin_offsets(keys, nbins):
    """Counting-sort offsets: start[b] = how many keys are below b, (nbins + 1,)."""
    start = np.zeros(nbins + 1, dtype=np.int64)
    for k in range(keys.shape[0]):
        start[keys[k] + 1] += 1
    for b in range(nbins):
        start[b + 1] += start[b]
    return start


@njit(cache=True)
def _bin(x, h, lo, csize, ncell):
    """Counting sort of particles by cell.

    Returns (cell_start, order, xt, hs): the first sorted particle of every cell,
    the original index of every sorted particle, and cell-sorted copies of the
    coordinates by axis, ``xt`` (3, n) with zero rows on missing axes, and of `h`.
    """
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
    cell_start = bin_offsets(cell_of, total)
    cursor = cell_start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    xt = np.zeros((3, n))
    hs = np.empty(n)
    for i in range(n):
        s = cursor[cell_of[i]]
        cursor[cell_of[i]] += 1
        order[s] = i
        hs[s] = h[i]
        for a in range(d):
            xt[a, s] = x[i, a]
    return cell_start, order, xt, hs


@njit(cache=True, inline="always")
def _visit(x0, x1, x2, hs, si, j0, j1, s0, s1, s2, half_support, uniform, r2, hits, m, fill):
    """Test the candidates sj in [j0, j1) against particle si; returns the updated count m.

    ``x0, x1, x2`` are the cell-sorted coordinates by axis (zeros on missing
    axes, which add exactly 0 to r^2); ``s`` is the periodic image shift of the
    run, subtracted after the difference so that t equals the minimum image
    ``t - L rint(t / L)`` of the brute-force test bit for bit.  The distances go
    to the scratch ``r2`` in a branch-free (vectorised) loop; then the hits are
    counted, or compacted into ``hits[m:]`` without branches (which is why
    `hits` must hold every candidate).
    """
    y0, y1, y2 = x0[si], x1[si], x2[si]
    hi = hs[si]
    rc = half_support * (hi + hi)
    rc2 = rc * rc
    a = np.uint64(j0)
    for sj in range(a, np.uint64(j1)):
        t0 = (y0 - x0[sj]) - s0
        t1 = (y1 - x1[sj]) - s1
        t2 = (y2 - x2[sj]) - s2
        r2[sj - a] = t0 * t0 + t1 * t1 + t2 * t2
    for sj in range(a, np.uint64(j1)):
        if not uniform:
            rc = half_support * (hi + hs[sj])
            rc2 = rc * rc
        if fill:
            hits[np.uint64(m)] = sj
        m += r2[sj - a] < rc2
    return m


@njit(cache=True, parallel=True)
def _scan(xt, hs, order, support, uniform, per, length, ncell, span, cell_start, indptr, indices,
          fill):  # fmt: skip
    """Visit candidate pairs on the cell-sorted copies ``xt`` (3, n) and ``hs``.

    ``fill`` false: count the neighbours of particle i into ``indptr[i + 1]``.
    ``fill`` true: write them, unsorted, into ``indices[indptr[i]:indptr[i + 1]]``.

    Cells are at least rc / span wide, so the neighbours of a cell lie within
    +-span cells on every axis.  Cells are numbered with the last axis fastest,
    so the 2 span + 1 cells along the last axis are one contiguous run of sorted
    particles: a particle scans (2 span + 1)^(d-1) runs (a periodic wrap splits
    a run in two) instead of (2 span + 1)^d cells.  Parallel over lines of cells
    along the last axis; each row belongs to one cell, so no two threads write it.
    """
    d = ncell.shape[0]
    nlast = ncell[d - 1]
    nlines = 1
    for a in range(d - 1):
        nlines *= ncell[a]
    nq_max = 1
    for a in range(d - 1):
        nq_max *= 2 * span[a] + 1
    half_support = 0.5 * support
    x0, x1, x2 = xt[0], xt[1], xt[2]
    for lu in prange(nlines):
        line = np.int64(lu)  # prange indices are unsigned; keep cell arithmetic signed
        # neighbour lines: first cell of each, and its image shift (s0, s1, s2) on
        # axes 0..d-2; the shift on the last axis depends on the run
        base = np.empty(nq_max, dtype=np.int64)
        shift = np.zeros((nq_max, 3))
        nq = 0
        for code in range(nq_max):
            rest, rem, b, stride, inside = line, code, 0, nlast, True
            for a in range(d - 2, -1, -1):
                width = 2 * span[a] + 1
                kk = rest % ncell[a] + rem % width - span[a]
                rest //= ncell[a]
                rem //= width
                img = 0
                if kk < 0 or kk >= ncell[a]:
                    if not per[a]:
                        inside = False
                        break
                    img = -1 if kk < 0 else 1
                    kk -= img * ncell[a]
                b += kk * stride
                stride *= ncell[a]
                shift[nq, a] = img * length[a]
            if inside:
                base[nq] = b
                nq += 1
        nr_max = 3 * nq
        run_lo = np.empty(nr_max, dtype=np.int64)
        run_hi = np.empty(nr_max, dtype=np.int64)
        run_shift = np.zeros((nr_max, 3))
        r2 = np.empty(64)
        hits = np.empty(64, dtype=np.int64)
        for k in range(nlast):
            c = line * nlast + k
            if cell_start[c] == cell_start[c + 1]:
                continue
            # the runs of this cell: cells [k - span, k + span] along the last axis of
            # every neighbour line, clipped, or wrapped (split, with their shifts)
            nr, most, total = 0, 0, 0
            for q in range(nq):
                lo, hi = k - span[d - 1], k + span[d - 1]
                for part in range(3):
                    if part == 0:  # wrapped below 0, or the clipped/unwrapped middle
                        if per[d - 1] and lo < 0:
                            a0, a1, img = lo + nlast, nlast - 1, -1.0
                        else:
                            continue
                    elif part == 1:
                        if per[d - 1] and hi >= nlast:
                            a0, a1, img = 0, hi - nlast, 1.0
                        else:
                            continue
                    else:
                        a0, a1, img = max(lo, 0), min(hi, nlast - 1), 0.0
                    j0 = cell_start[base[q] + a0]
                    j1 = cell_start[base[q] + a1 + 1]
                    if j0 == j1:
                        continue
                    run_lo[nr], run_hi[nr] = j0, j1
                    for a in range(d - 1):
                        run_shift[nr, a] = shift[q, a]
                    run_shift[nr, d - 1] = img * length[d - 1]
                    nr += 1
                    most = max(most, j1 - j0)
                    total += j1 - j0
            if most > r2.size:
                r2 = np.empty(2 * most)
            if fill and total > hits.size:
                hits = np.empty(2 * total, dtype=np.int64)
            for si in range(cell_start[c], cell_start[c + 1]):
                m = 0
                for t in range(nr):
                    m = _visit(
                        x0, x1, x2, hs, si, run_lo[t], run_hi[t], run_shift[t, 0],
                        run_shift[t, 1], run_shift[t, 2], half_support, uniform, r2, hits, m, fill,
                    )  # fmt: skip
                i = order[si]
                if fill:
                    p = indptr[i]
                    for e in range(m):
                        indices[p + e] = order[hits[e]]
                else:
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


@njit(cache=True)
def _drop_pairs(indptr, indices, apart):
    """The pattern without the pairs (i, j), i != j, of two `apart` particles (rows stay
    sorted; compacted in place, one pass)."""
    n = indptr.shape[0] - 1
    out_ptr = np.zeros(n + 1, dtype=np.int64)
    q = 0
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i or not (apart[i] and apart[j]):
                indices[q] = j
                q += 1
        out_ptr[i + 1] = q
    return out_ptr, indices[:q].copy()


@njit(cache=True, parallel=True)
def _measure(x, per, length, indptr, indices, dx, r):
    """Pair vectors and distances of every stored pair (the rint only on periodic axes)."""
    d = x.shape[1]
    wrap = False
    for a in range(d):
        wrap |= per[a]
    for i in prange(indptr.shape[0] - 1):
        for p in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            j = np.uint64(indices[p])
            r2 = 0.0
            for a in range(d):
                t = x[i, a] - x[j, a]
                if wrap and per[a]:
                    t -= length[a] * np.rint(t / length[a])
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
