"""Smoothed-aggregation algebraic multigrid as a preconditioner: the "amg" entry.

The set-up is PyAMG's; the W- (default) or V-cycle of a symmetric system runs in
numba (:class:`_SymmetricAMG`: a forward Gauss-Seidel sweep fused with the residual
and its restriction, the coarse correction, a backward sweep, the sweeps of a large
level in row blocks on every thread), the V-cycle of a non-symmetric one through
PyAMG's levels with damped Jacobi (:class:`_AMG`).  See
:func:`build_amg` and :mod:`isph.poisson.preconditioners` for the row scaling.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numba import njit, prange

from ..config import PARALLEL_THRESHOLD, balanced_cuts, max_threads, threads_for
from .preconditioners import PRECONDITIONERS, Preconditioner, as_square_csr, diagonal_signs
from .symmetry import is_symmetric, row_scaled, sign_scaled

__all__ = ["build_amg"]


@dataclass
class _Level:
    """One level of a V-cycle: matrix, transfer operators, smoothers x <- smooth(A, x, b)."""

    A: sp.csr_array
    P: sp.csr_array | None = None
    R: sp.csr_array | None = None
    pre: Callable | None = None
    post: Callable | None = None


def _vcycle(levels: list[_Level], coarse: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """One V-cycle from x = 0 on ``levels``; the coarsest level is solved by ``coarse @ b``."""
    stack = []
    for lvl in levels[:-1]:  # down-sweep: pre-smooth, restrict the residual
        x[:] = 0.0
        lvl.pre(lvl.A, x, b)
        stack.append((lvl, x, b))
        b = lvl.R @ (b - lvl.A @ x)
        x = np.empty_like(b)
    x[:] = coarse @ b
    for lvl, xf, bf in reversed(stack):  # up-sweep: correct, post-smooth
        xf += lvl.P @ x
        lvl.post(lvl.A, xf, bf)
        x = xf


def _jacobi_smoother(diagonal: np.ndarray, omega: float, sweeps: int) -> Callable:
    """Damped Jacobi, x <- x + omega D^{-1} (b - A x), `sweeps` times."""
    dinv = omega / diagonal

    def smooth(A, x, b):
        for _ in range(sweeps):
            x += dinv * (b - A @ x)

    return smooth


class _AMG(Preconditioner):
    """One SA V-cycle on :math:`B = S A`; the transpose is the V-cycle of ``levels_t``."""

    def __init__(self, levels, levels_t, coarse, sign, symmetric) -> None:
        super().__init__("amg", levels[0].A.shape[0], symmetric and bool(np.all(sign == sign[0])))
        self.levels, self.levels_t, self.coarse, self.sign = levels, levels_t, coarse, sign

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        _vcycle(self.levels, self.coarse, self.sign * r, out)
        return out

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        _vcycle(self.levels_t, self.coarse.T, r, out)
        out *= self.sign
        return out


@njit(cache=True)
def _diagonal_positions(indptr, indices):  # pragma: no cover - numba
    """Position of the diagonal entry of every row of a sorted CSR matrix (-1: none)."""
    n = indptr.size - 1
    out = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] >= i:
                if indices[p] == i:
                    out[i] = p
                break
    return out


@njit(cache=True)
def _bandwidth(indptr, indices):  # pragma: no cover - numba
    """max |i - j| over the stored entries of a sorted CSR matrix."""
    w = 0
    for i in range(indptr.size - 1):
        if indptr[i + 1] > indptr[i]:
            w = max(w, indices[indptr[i + 1] - 1] - i, i - indices[indptr[i]])
    return w


@njit(cache=True, parallel=True)
def _smooth_and_restrict(
    indptr, indices, data, diag, dinv, b, x, Pp, Pi, Pd, bc, parts, lag, cuts
):  # pragma: no cover - numba
    """x = one forward Gauss-Seidel sweep from x = 0 in each row block; bc = P^T (b - A x).

    The rows are cut into blocks (`cuts`), one a thread; each block sweeps its rows
    with the couplings to the other blocks left out (hybrid Gauss-Seidel: from a
    zero guess those partners are zero anyway), so a sweep reads only the strictly
    lower part of a row inside its block, x_i = (b_i - sum_{s<=j<i} a_ij x_j) / a_ii.
    A row whose partners all lie in its block then has the residual
    b_i - sum_j a_ij x_j = -sum_{j>i} a_ij x_j (the rest cancels by construction);
    it needs x up to i + bandwidth, so it is formed `lag` (>= the bandwidth) rows
    behind the sweep, while row i is still in cache: A is read from memory once.
    The few rows coupled to another block get their full residual once every block
    has swept.  Each residual is restricted as it is formed (row i of P scattered
    into the block's own coarse vector, `parts`), never stored; the blocks' coarse
    vectors are summed in a fixed order, so the result does not depend on the
    threads' timing.  One block is the classic sweep.  Unsigned indices spare
    numba's negative-index test.
    """
    nb = cuts.size - 1
    for t in prange(nb):
        lo, hi = cuts[t], cuts[t + 1]
        part = parts[t]
        part[:] = 0.0
        for i in range(lo, hi + lag):
            if i < hi:
                s = b[i]
                for p in range(np.uint64(indptr[i]), np.uint64(diag[i])):
                    j = indices[p]
                    if j >= lo:
                        s -= data[p] * x[np.uint64(j)]
                x[i] = s * dinv[i]
            k = i - lag
            if k >= lo and indptr[k + 1] > indptr[k]:
                if indices[indptr[k]] >= lo and indices[indptr[k + 1] - 1] < hi:
                    r = 0.0
                    for p in range(np.uint64(diag[k] + 1), np.uint64(indptr[k + 1])):
                        r -= data[p] * x[np.uint64(indices[p])]
                    for q in range(np.uint64(Pp[k]), np.uint64(Pp[k + 1])):
                        part[np.uint64(Pi[q])] += Pd[q] * r
    if nb > 1:
        for t in prange(nb):
            lo, hi = cuts[t], cuts[t + 1]
            part = parts[t]
            for k in range(lo, hi):
                if indptr[k + 1] > indptr[k] and (
                    indices[indptr[k]] < lo or indices[indptr[k + 1] - 1] >= hi
                ):
                    r = b[k]
                    for p in range(np.uint64(indptr[k]), np.uint64(indptr[k + 1])):
                        r -= data[p] * x[np.uint64(indices[p])]
                    for q in range(np.uint64(Pp[k]), np.uint64(Pp[k + 1])):
                        part[np.uint64(Pi[q])] += Pd[q] * r
    m = bc.size
    chunk = (m + nb - 1) // nb
    for t in prange(nb):
        for c in range(t * chunk, min(m, (t + 1) * chunk)):
            v = parts[0, c]
            for u in range(1, nb):
                v += parts[u, c]
            bc[c] = v


@njit(cache=True, parallel=True)
def _correct_and_smooth(
    indptr, indices, data, dinv, b, x, Pp, Pi, Pd, xc, held, lag, cuts
):  # pragma: no cover - numba
    """x += P xc, then one backward Gauss-Seidel sweep in each row block (the adjoint
    of :func:`_smooth_and_restrict`'s forward one).

    With one block the sweep of row i reads x down to i - bandwidth, so the
    correction runs `lag` rows ahead of it, in one pass.  With several, every row
    is corrected first and its corrected value `held`: a block's sweep reads its
    partners in other blocks from there (the values before any sweep, as the
    adjoint of the forward block sweep needs, and not another thread's work in
    progress).
    """
    nb = cuts.size - 1
    if nb == 1:
        n = indptr.size - 1
        for step in range(n + lag):
            c = n - 1 - step
            if c >= 0:
                s = 0.0
                for q in range(np.uint64(Pp[c]), np.uint64(Pp[c + 1])):
                    s += Pd[q] * xc[np.uint64(Pi[q])]
                x[c] += s
            i = c + lag
            if i < n:
                s = b[i]
                for p in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
                    s -= data[p] * x[np.uint64(indices[p])]
                x[i] += s * dinv[i]
        return
    for t in prange(nb):
        for c in range(cuts[t], cuts[t + 1]):
            s = 0.0
            for q in range(np.uint64(Pp[c]), np.uint64(Pp[c + 1])):
                s += Pd[q] * xc[np.uint64(Pi[q])]
            x[c] += s
            held[c] = x[c]
    for t in prange(nb):
        lo, hi = cuts[t], cuts[t + 1]
        for i in range(hi - 1, lo - 1, -1):
            s = b[i]
            for p in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
                j = indices[p]
                if j >= lo and j < hi:
                    s -= data[p] * x[np.uint64(j)]
                else:
                    s -= data[p] * held[np.uint64(j)]
            x[i] += s * dinv[i]


class _SymmetricAMG(Preconditioner):
    """One SA W- or V-cycle on a symmetric :math:`B = S A`, in numba, with preallocated
    vectors.

    Per level: a forward Gauss-Seidel sweep from zero fused with the residual and
    its restriction by :math:`P^T` (one pass over :math:`A_l`), the coarse
    correction, a backward sweep; the coarsest level is solved by a dense
    pseudo-inverse.  In a W-cycle (`gamma` = 2) the coarse correction of every
    level above the coarsest is two cycles of the next one (the second on the
    first's residual), which costs little: each level has a twentieth of the
    entries of the one above it.  Forward and backward sweeps are adjoint,
    :math:`R = P^T`, and two cycles of a symmetric one are symmetric, so
    :math:`M_B^{-1}` is symmetric: :math:`M_A^{-T} = S M_B^{-1}` is applied as
    ``sign * cycle(r)``.  The work vectors make one object unsafe to share
    between threads.
    """

    def __init__(self, levels, coarse, sign, gamma: int = 2) -> None:
        super().__init__("amg", levels[0].A.shape[0], bool(np.all(sign == sign[0])))
        self.levels, self.coarse, self.sign, self.gamma = levels, coarse, sign, gamma
        n = [lvl.A.shape[0] for lvl in levels] + [coarse.shape[0]]
        self._x = [np.empty(k) for k in n]
        self._b = [np.empty(k) for k in n]
        self._r = [np.empty(k) for k in n]  # a level's residual and correction (W)
        self._e = [np.empty(k) for k in n]

    def sign_symmetric(self, signs: np.ndarray) -> bool:
        return bool(np.array_equal(signs, self.sign))

    def _cycle(self, b0: np.ndarray, out: np.ndarray) -> np.ndarray:
        self._visit(0, b0, out)
        return out

    def _visit(self, k: int, b: np.ndarray, x: np.ndarray) -> None:
        """x = the cycle on level k from x = 0 for the right-hand side b."""
        if k == len(self.levels):
            np.dot(self.coarse, b, out=x)
            return
        lvl = self.levels[k]
        A, P = lvl.A, lvl.P
        bc, xc = self._b[k + 1], self._x[k + 1]
        threads_for(lvl.work)
        _smooth_and_restrict(
            A.indptr, A.indices, A.data, lvl.diag, lvl.dinv, b, x,
            P.indptr, P.indices, P.data, bc, lvl.parts, lvl.lag, lvl.cuts,
        )  # fmt: skip
        self._visit(k + 1, bc, xc)
        if k + 1 < len(self.levels):
            rc, ec = self._r[k + 1], self._e[k + 1]
            for _ in range(self.gamma - 1):
                np.subtract(bc, self.levels[k + 1].A @ xc, out=rc)
                self._visit(k + 1, rc, ec)
                xc += ec
        threads_for(lvl.work)
        _correct_and_smooth(
            A.indptr, A.indices, A.data, lvl.dinv, b, x, P.indptr, P.indices, P.data,
            xc, lvl.held, lvl.lag, lvl.cuts,
        )  # fmt: skip

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._cycle(np.multiply(self.sign, r, out=self._b[0]), out)

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.copyto(self._b[0], r)
        self._cycle(self._b[0], out)
        out *= self.sign
        return out


@dataclass
class _BlockLevel:
    """One level of :class:`_SymmetricAMG`: sorted CSR A, the positions of its diagonal
    and its inverse, P, the bandwidth (the fused sweeps' lag), the row blocks swept
    in parallel (`cuts`) with their work vectors, and the work for the thread count."""

    A: sp.csr_array
    diag: np.ndarray
    dinv: np.ndarray
    P: sp.csr_array
    lag: int
    cuts: np.ndarray
    parts: np.ndarray  # (blocks, n coarse): each block's restricted residual
    held: np.ndarray  # (n,): the corrected x a block reads of the others'
    work: int


def _symmetric_levels(ml, blocks: int, block_nnz: int) -> list[_BlockLevel] | None:
    """The levels of `ml` for :class:`_SymmetricAMG`, each with at least `block_nnz`
    stored entries cut into `blocks` row blocks of about equal entries (the others one
    block); None if a diagonal entry is missing or not positive (then PyAMG's own
    cycle is used)."""
    levels = []
    for lvl in ml.levels[:-1]:
        A = sp.csr_array(lvl.A)
        A.sort_indices()
        P = sp.csr_array(lvl.P)
        diag = _diagonal_positions(A.indptr, A.indices)
        if (diag < 0).any():
            return None
        d = A.data[diag]
        if not (d > 0).all():
            return None
        nb = blocks if A.nnz >= block_nnz else 1
        cuts = balanced_cuts(A.indptr, nb)
        levels.append(_BlockLevel(
            A, diag, 1.0 / d, P, int(_bandwidth(A.indptr, A.indices)), cuts,
            np.empty((nb, P.shape[1])), np.empty(A.shape[0] if nb > 1 else 0),
            A.nnz if nb > 1 else 0,
        ))  # fmt: skip
    return levels


@contextmanager
def _seeded_global_generator(seed: int = 0) -> Iterator[None]:
    """NumPy's global generator seeded, the caller's state restored after.

    PyAMG draws the start vectors of its eigenvalue estimates (the non-symmetric
    set-up's Jacobi weights, ``approximate_spectral_radius``) from the global
    generator, so two builds on the same matrix differed (its docs ask for
    ``numpy.random.seed``): a stagnating qmr + amg solve took 451-627 iterations
    from one call to the next.  Seeded, the same matrix gives the same preconditioner.
    """
    # the legacy global generator is the one PyAMG calls (np.random.rand)
    state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


@PRECONDITIONERS.register("amg")
def build_amg(
    A: object,
    *,
    max_coarse: int = 100,
    sweeps: int = 1,
    blocks: int | None = None,
    block_nnz: int = PARALLEL_THRESHOLD,
    cycle: str = "W",
) -> Preconditioner:
    """Smoothed-aggregation AMG (PyAMG [3]_), one cycle from a zero guess.

    Symmetric :math:`B`: one forward Gauss-Seidel sweep before and one backward
    sweep after each coarse correction, :math:`R = P^T` (a symmetric operator,
    so :math:`M_B^{-T} = M_B^{-1}`), run by :class:`_SymmetricAMG`.  The sweeps of
    a level with at least `block_nnz` stored entries run in `blocks` row blocks at
    once (default: the numba thread count), hybrid Gauss-Seidel [4]_: each block
    sweeps its own rows, its couplings to the other blocks taken from the values
    before the sweep.  The forward block sweep is Gauss-Seidel on
    :math:`D + L_B` (:math:`L_B` the strictly lower part inside the diagonal
    blocks), the backward one on :math:`D + L_B^T`, so the cycle stays symmetric;
    it loses only the couplings across the blocks' few boundary rows (particles
    are in space-filling-curve order).  The blocks are fixed at the set-up: the
    result does not depend on the threads' timing.  `cycle` "W" (default) or "V":
    the W-cycle corrects every level but the coarsest with two cycles of the next
    one; the aggregates are large (each level has ~1/20 of the entries of the one
    above), so it costs a few per cent more than a V-cycle, and it cut the CG
    iterations of the Lagrangian cavity's pressure at 1e5 unknowns from 36 to 23
    (2D; the 3D dam break's 29 stay 29, bounded there by how far S is from K:
    ``docs/benchmarks.md``).  The set-up
    takes the pattern of B as strength of connection (what PyAMG's default
    'symmetric' test with theta = 0 keeps), no candidate improvement, and the
    local (Gershgorin) Jacobi weight for the prolongator, which needs no
    eigenvalue estimate.  Measured on the 2D benchmark systems (n = 1e5, 1e6)
    against PyAMG's defaults: the cycle costs half (two passes over A instead of
    four sweeps plus a residual), the set-up a third, for 25-28 instead of 16-18
    QMR iterations, a net gain.
    Non-symmetric :math:`B`: ``symmetry='nonsymmetric'`` with damped Jacobi
    (`sweeps` pre and post).  Since :math:`(I - \\omega D^{-1}A)^T A^{-T}
    = A^{-T}(I - \\omega A^T D^{-1})`, the transposed cycle is the V-cycle on
    :math:`A_l^T` with prolongation :math:`R_l^T`, restriction :math:`P_l^T`,
    the same :math:`\\omega_l` and pre/post sweep counts swapped.
    Deterministic: the set-up runs with NumPy's global generator seeded
    (:func:`_seeded_global_generator`).

    References
    ----------
    .. [4] A. H. Baker, R. D. Falgout, T. V. Kolev, U. M. Yang, "Multigrid
       smoothers for ultraparallel computing", SIAM J. Sci. Comput. 33 (2011)
       2864-2887 (hybrid Gauss-Seidel, its symmetric form).
    """
    nb = max_threads() if blocks is None else int(blocks)
    if nb < 1:
        raise ValueError(f"blocks: must be at least 1, got {blocks}")
    if cycle not in _GAMMA:
        raise ValueError(f"cycle: must be one of {sorted(_GAMMA)}, got {cycle!r}")
    with _seeded_global_generator():
        return _build_amg(A, max_coarse, sweeps, nb, int(block_nnz), _GAMMA[cycle])


#: the coarse corrections per level of each cycle
_GAMMA = {"V": 1, "W": 2}


def _build_amg(
    A: object, max_coarse: int, sweeps: int, blocks: int, block_nnz: int, gamma: int
) -> Preconditioner:
    """The set-up of :func:`build_amg`."""
    import pyamg
    from pyamg.util.linalg import approximate_spectral_radius

    A = as_square_csr(A)
    sign = diagonal_signs(A, "amg")
    B = sign_scaled(A, sign)
    symmetric = is_symmetric(B)
    if symmetric:
        ml = pyamg.smoothed_aggregation_solver(
            B,
            max_coarse=max_coarse,
            strength=None,  # = 'symmetric' with PyAMG's theta = 0: the pattern of B
            improve_candidates=None,
            smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"}),
            presmoother=("gauss_seidel", {"sweep": "symmetric"}),
            postsmoother=("gauss_seidel", {"sweep": "symmetric"}),
        )
        levels = _symmetric_levels(ml, blocks, block_nnz)
        Ac = ml.levels[-1].A.toarray()
        coarse = scipy.linalg.pinv(Ac)
        coarse = 0.5 * (coarse + coarse.T)  # pinv of a symmetric matrix, symmetric to round-off
        if levels is not None and levels:
            return _SymmetricAMG(levels, coarse, sign, gamma)
        # a level without a positive diagonal: PyAMG's symmetric Gauss-Seidel cycle
        levels = [
            _Level(lvl.A, lvl.P, lvl.R, lvl.presmoother, lvl.postsmoother) for lvl in ml.levels[:-1]
        ]
        levels.append(_Level(ml.levels[-1].A))
        return _AMG(levels, levels, coarse, sign, symmetric)
    ml = pyamg.smoothed_aggregation_solver(
        B, symmetry="nonsymmetric", max_coarse=max_coarse, presmoother=None, postsmoother=None
    )
    levels, levels_t = [], []
    for lvl in ml.levels[:-1]:
        Al = sp.csr_array(lvl.A)
        omega = (4.0 / 3.0) / approximate_spectral_radius(row_scaled(Al, 1.0 / Al.diagonal()))
        # diag(A^T) = diag(A), so one smoother object serves A and A^T; equal pre and
        # post sweep counts make the swap of the transposed cycle a no-op.
        smooth = _jacobi_smoother(Al.diagonal(), omega, sweeps)
        levels.append(_Level(Al, lvl.P, lvl.R, smooth, smooth))
        levels_t.append(_Level(Al.T.tocsr(), lvl.R.T.tocsr(), lvl.P.T.tocsr(), smooth, smooth))
    Ac = ml.levels[-1].A.toarray()
    coarse = scipy.linalg.pinv(Ac)
    levels.append(_Level(ml.levels[-1].A))
    levels_t.append(_Level(sp.csr_array(Ac.T)))
    return _AMG(levels, levels_t, coarse, sign, symmetric)
