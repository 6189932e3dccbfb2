"""Preconditioners for the pressure Poisson system: none, jacobi, ilu, ic, amg.

Each registry entry is a factory ``build(A) -> Preconditioner``.  A
:class:`Preconditioner` applies :math:`M^{-1}` (``matvec``) and its transpose
:math:`M^{-T}` (``rmatvec``); QMR and BiCG need both.  The transpose is exact
(to round-off) for every entry, so ``<M^{-1} x, y> == <x, M^{-T} y>``.

Poisson matrices in isph mix Laplacian rows (negative diagonal) with Dirichlet
identity rows (+1 diagonal) that are decoupled from them.  ``ic`` and ``amg``
need a positive diagonal, so they work on the row-scaled matrix
:math:`B = S A`, :math:`S = \\operatorname{diag}(\\operatorname{sign} a_{ii})`:
:math:`M_A^{-1} = M_B^{-1} S` and :math:`M_A^{-T} = S M_B^{-T}`.

References
----------
.. [1] Y. Saad, *Iterative Methods for Sparse Linear Systems*, 2nd ed., SIAM
   (2003), ch. 10 (Jacobi, ILU, IC(0)).
.. [2] T. A. Manteuffel, "An incomplete factorization technique for positive
   definite linear systems", Math. Comp. 34 (1980) 473-497 (diagonal shift).
.. [3] P. Vanek, J. Mandel, M. Brezina, "Algebraic multigrid by smoothed
   aggregation", Computing 56 (1996) 179-196; N. Bell, L. Olson, J. Schroder,
   PyAMG (2023).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from ..errors import InputError, SingularSystemError
from ..registry import Registry

PRECONDITIONERS: Registry[Callable[..., Preconditioner]] = Registry(
    "preconditioner", argument="preconditioner"
)


def is_symmetric(A: sp.spmatrix | sp.sparray, rtol: float = 1e-10) -> bool:
    """True if ``max|A - A^T| <= rtol * max|A|`` (relative max-norm test)."""
    return is_sign_symmetric(A, None, rtol)


def is_sign_symmetric(
    A: sp.spmatrix | sp.sparray, signs: np.ndarray | None, rtol: float = 1e-10
) -> bool:
    """True if :math:`S A` is symmetric, :math:`S = \\operatorname{diag}(signs)` (None: I).

    Same test as :func:`is_symmetric`, ``max|SA - (SA)^T| <= rtol * max|A|``.  A
    canonical CSR matrix with a symmetric pattern is checked in one pass over its
    arrays, stopping at the first asymmetric pair (no transpose is formed: 10x
    faster at nnz = 2e7); anything else falls back to the sparse difference.
    """
    A = sp.csr_array(A)
    n = A.shape[0]
    s = np.ones(n) if signs is None else np.asarray(signs, dtype=np.float64)
    if A.shape[0] == A.shape[1] and A.has_canonical_format and A.nnz:
        verdict = _sign_symmetry(A.indptr, A.indices, A.data, s, rtol)
        if verdict >= 0:  # -1: the pattern is not symmetric
            return bool(verdict)
    scale = abs(A).max() if A.nnz else 0.0
    B = _row_scaled(A, s) if signs is not None else A
    D = B - B.T
    return bool(D.nnz == 0 or abs(D).max() <= rtol * scale)


@njit(cache=True)
def _sign_symmetry(indptr, indices, data, s, rtol):  # pragma: no cover - numba
    """1 if |s_i a_ij - s_j a_ji| <= rtol max|a| for all pairs of a sorted CSR matrix,
    0 if not, -1 if its pattern is not symmetric and no stored pair decides (the
    caller then compares the unmatched entries).

    Rows are visited in ascending order, so the entries (j, i), i < j, of row j are
    met in ascending i: a cursor per row finds the mirror of (i, j) in O(1).
    """
    n = indptr.size - 1
    scale = 0.0
    for p in range(data.size):
        scale = max(scale, abs(data[p]))
    tol = rtol * scale
    cursor = indptr[:-1].copy()
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j <= i:
                continue
            q = cursor[j]
            if q >= indptr[j + 1] or indices[q] != i:
                return -1
            cursor[j] = q + 1
            if not abs(s[i] * data[p] - s[j] * data[q]) <= tol:
                return 0  # one asymmetric pair decides, whatever the rest of the pattern
    for j in range(n):  # every lower entry of row j must have been matched
        q = cursor[j]
        if q < indptr[j + 1] and indices[q] < j:
            return -1
    return 1


class Preconditioner(spla.LinearOperator):
    """An operator applying :math:`M^{-1}` and :math:`M^{-T}`.

    ``matvec(r)`` / ``rmatvec(r)`` follow :class:`scipy.sparse.linalg.LinearOperator`;
    the solvers call ``matvec_into(r, out)`` / ``rmatvec_into(r, out)``, which
    write into a preallocated `out` (never aliasing `r`) and return it.

    Attributes
    ----------
    name : str
        Registry name.
    symmetric : bool
        True if :math:`M^{-1}` is symmetric (so ``rmatvec == matvec``).
    """

    def __init__(self, name: str, n: int, symmetric: bool) -> None:
        super().__init__(dtype=np.float64, shape=(n, n))
        self.name = name
        self.symmetric = symmetric

    def sign_symmetric(self, signs: np.ndarray) -> bool:
        """True if :math:`M^{-T} = S M^{-1} S` with :math:`S = \\operatorname{diag}(signs)`.

        Then QMR on an A with S A symmetric needs neither :math:`A^T` nor
        :math:`M^{-T}` (see :func:`isph.poisson.krylov.qmr_sign_symmetric_steps`).
        A symmetric :math:`M^{-1}` qualifies for S = +-I.
        """
        return self.symmetric and bool(np.all(signs == signs[0]))

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _matvec(self, r: np.ndarray) -> np.ndarray:
        r = np.ascontiguousarray(r, dtype=np.float64).ravel()
        return self.matvec_into(r, np.empty_like(r))

    def _rmatvec(self, r: np.ndarray) -> np.ndarray:
        r = np.ascontiguousarray(r, dtype=np.float64).ravel()
        return self.rmatvec_into(r, np.empty_like(r))

    def __repr__(self) -> str:
        return f"<{self.name} preconditioner, n={self.shape[0]}>"


class _Diagonal(Preconditioner):
    """:math:`M^{-1} = \\operatorname{diag}(d)`; symmetric, so rmatvec = matvec."""

    def __init__(self, name: str, dinv: np.ndarray | None, n: int) -> None:
        super().__init__(name, n, symmetric=True)
        self.dinv = dinv

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        if self.dinv is None:
            np.copyto(out, r)
        else:
            np.multiply(r, self.dinv, out=out)
        return out

    rmatvec_into = matvec_into

    def sign_symmetric(self, signs: np.ndarray) -> bool:
        return True  # diagonal matrices commute with S


def as_square_csr(A: object, name: str = "A") -> sp.csr_array:
    """`A` as a float64 CSR array in canonical form (sorted, no duplicates); copies if needed."""
    try:
        B = sp.csr_array(A, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        msg = f"{name} must be a sparse or dense matrix; got {type(A).__name__}"
        raise InputError(msg) from exc
    if B.ndim != 2 or B.shape[0] != B.shape[1] or B.shape[0] == 0:
        raise InputError(f"{name} must be a non-empty square matrix; got shape {B.shape}")
    if not B.has_canonical_format:
        B = B.copy()
        B.sum_duplicates()
    return B


def _diagonal_signs(A: sp.csr_array, name: str) -> np.ndarray:
    """sign(diag A) as floats; a zero diagonal entry is an error naming the row."""
    d = A.diagonal()
    zero = np.flatnonzero(d == 0)
    if zero.size:
        raise InputError(
            f"preconditioner={name!r} needs a non-zero diagonal; A[{zero[0]}, {zero[0]}] == 0 "
            f"(row {zero[0]}, {zero.size} zero diagonal entries in all)"
        )
    return np.sign(d)


def _row_scaled(A: sp.csr_array, s: np.ndarray) -> sp.csr_array:
    """B = diag(s) A without a sparse product (one numba pass over the data)."""
    data = np.empty_like(A.data)
    _scale_rows(A.indptr, A.data, np.asarray(s, dtype=np.float64), data)
    return sp.csr_array((data, A.indices.copy(), A.indptr.copy()), shape=A.shape)


@njit(cache=True)
def _scale_rows(indptr, data, s, out):  # pragma: no cover - numba
    for i in range(indptr.size - 1):
        for p in range(indptr[i], indptr[i + 1]):
            out[p] = s[i] * data[p]


@PRECONDITIONERS.register("none")
def build_identity(A: object) -> Preconditioner:
    """No preconditioning, :math:`M = I`."""
    return _Diagonal("none", None, as_square_csr(A).shape[0])


@PRECONDITIONERS.register("jacobi")
def build_jacobi(A: object) -> Preconditioner:
    """Jacobi (diagonal) preconditioner, :math:`M = \\operatorname{diag}(A)` [1]_ §10.2."""
    A = as_square_csr(A)
    _diagonal_signs(A, "jacobi")
    return _Diagonal("jacobi", 1.0 / A.diagonal(), A.shape[0])


class _ILU(Preconditioner):
    """:math:`M^{-1}` from SuperLU's incomplete LU; the transpose solve uses ``trans='T'``."""

    def __init__(self, lu: spla.SuperLU, n: int) -> None:
        super().__init__("ilu", n, symmetric=False)
        self.lu = lu

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.copyto(out, self.lu.solve(r))
        return out

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.copyto(out, self.lu.solve(r, trans="T"))
        return out


@PRECONDITIONERS.register("ilu")
def build_ilu(
    A: object,
    *,
    drop_tol: float = 1e-4,
    fill_factor: float = 10.0,
    permc_spec: str = "MMD_AT_PLUS_A",
) -> Preconditioner:
    """Threshold incomplete LU, ``scipy.sparse.linalg.spilu`` (SuperLU ILUTP) [1]_ §10.4.

    The column ordering defaults to minimum degree on :math:`A^T + A` (SPH
    matrices have a symmetric pattern): on a 300 x 300 Poisson grid it needs
    7 QMR iterations where SuperLU's default COLAMD needs 380 at the same fill.
    """
    A = as_square_csr(A)
    try:
        lu = spla.spilu(
            A.tocsc(), drop_tol=drop_tol, fill_factor=fill_factor, permc_spec=permc_spec
        )
    except RuntimeError as exc:  # SuperLU reports an exactly singular factor
        raise SingularSystemError(
            f"preconditioner='ilu': the incomplete LU factorisation failed ({exc}); "
            "the matrix is (numerically) singular - fix the gauge or use 'jacobi'/'amg'"
        ) from exc
    return _ILU(lu, A.shape[0])


# --- incomplete Cholesky IC(0) -------------------------------------------------


@njit(cache=True)
def _ic0_factor(indptr, indices, data):  # pragma: no cover - numba
    """In-place IC(0) of a lower triangle (CSR, sorted, diagonal last in each row).

    l_ik = (b_ik - sum_{j<k} l_ij l_kj) / l_kk,  l_ii = sqrt(b_ii - sum_{j<i} l_ij^2)
    on the sparsity pattern of tril(B) [1]_ Alg. 10.4.  Returns -1, or the row of
    the first non-positive pivot.
    """
    n = indptr.size - 1
    for i in range(n):
        start, diag = indptr[i], indptr[i + 1] - 1
        for kk in range(start, diag):
            k = indices[kk]
            s = data[kk]
            a, c, c_end = start, indptr[k], indptr[k + 1] - 1
            while a < kk and c < c_end:  # sparse dot of rows i and k left of column k
                ja, jc = indices[a], indices[c]
                if ja == jc:
                    s -= data[a] * data[c]
                    a += 1
                    c += 1
                elif ja < jc:
                    a += 1
                else:
                    c += 1
            data[kk] = s / data[c_end]
        s = data[diag]
        for a in range(start, diag):
            s -= data[a] * data[a]
        if not s > 0.0:
            return i
        data[diag] = math.sqrt(s)
    return -1


@njit(cache=True)
def _ic0_solve(indptr, indices, data, sign, r, out, sign_first):  # pragma: no cover - numba
    """out = (L L^T)^{-1} (S r) if sign_first else S (L L^T)^{-1} r."""
    # unsigned indices spare numba's negative-index test in the inner loops
    n = indptr.size - 1
    for i in range(n):  # forward: L y = r
        s = r[i] * sign[i] if sign_first else r[i]
        diag = np.uint64(indptr[i + 1] - 1)
        for kk in range(np.uint64(indptr[i]), diag):
            s -= data[kk] * out[np.uint64(indices[kk])]
        out[i] = s / data[diag]
    for i in range(n - 1, -1, -1):  # backward: L^T x = y, column-oriented on rows of L
        diag = np.uint64(indptr[i + 1] - 1)
        xi = out[i] / data[diag]
        out[i] = xi
        for kk in range(np.uint64(indptr[i]), diag):
            out[np.uint64(indices[kk])] -= data[kk] * xi
    if not sign_first:
        for i in range(n):
            out[i] *= sign[i]
    return out


class _IC(Preconditioner):
    """:math:`M_A^{-1} = (L L^T)^{-1} S`, :math:`M_A^{-T} = S (L L^T)^{-1}`."""

    def __init__(self, L: sp.csr_array, sign: np.ndarray) -> None:
        super().__init__("ic", L.shape[0], symmetric=bool(np.all(sign == sign[0])))
        self.L, self.sign = L, sign

    def sign_symmetric(self, signs: np.ndarray) -> bool:
        return bool(np.array_equal(signs, self.sign))  # M_A^{-T} = S M_B^{-1} = S M_A^{-1} S

    def _apply(self, r: np.ndarray, out: np.ndarray, sign_first: bool) -> np.ndarray:
        L = self.L
        return _ic0_solve(L.indptr, L.indices, L.data, self.sign, r, out, sign_first)

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._apply(r, out, True)

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._apply(r, out, False)


@PRECONDITIONERS.register("ic")
def build_ic(A: object, *, max_shifts: int = 20) -> Preconditioner:
    """Incomplete Cholesky IC(0) of :math:`B = S A` [1]_ §10.3.

    On a non-positive pivot the factorisation is retried on
    :math:`B + \\alpha \\operatorname{diag}(B)`, with
    :math:`\\alpha = 10^{-3}, 2 \\cdot 10^{-3}, ...` (Manteuffel's shift [2]_) and a warning.
    """
    A = as_square_csr(A)
    sign = _diagonal_signs(A, "ic")
    B = _row_scaled(A, sign)
    if not is_symmetric(B):
        raise InputError(
            "preconditioner='ic' needs a symmetric matrix (after scaling rows by the sign of "
            "their diagonal); A is not symmetric - use 'ilu', 'jacobi' or 'amg'"
        )
    lower = sp.csr_array(sp.tril(B, format="csr"))
    lower.sort_indices()
    diag_pos = lower.indptr[1:] - 1
    alpha = 0.0
    for _ in range(max_shifts + 1):
        data = lower.data.copy()
        data[diag_pos] *= 1.0 + alpha
        row = _ic0_factor(lower.indptr, lower.indices, data)
        if row < 0:
            break
        alpha = 1e-3 if alpha == 0.0 else 2.0 * alpha
    else:
        raise InputError(
            f"preconditioner='ic' broke down (non-positive pivot in row {row}) even with a "
            f"diagonal shift of {alpha / 2:g} * diag; use 'ilu' or 'amg'"
        )
    if alpha > 0.0:
        warnings.warn(
            f"incomplete Cholesky broke down; factorised B + {alpha:g} * diag(B) instead",
            RuntimeWarning,
            stacklevel=2,
        )
    L = sp.csr_array((data, lower.indices, lower.indptr), shape=lower.shape)
    return _IC(L, sign)


# --- smoothed aggregation AMG --------------------------------------------------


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


@njit(cache=True)
def _smooth_and_restrict(
    indptr, indices, data, diag, dinv, b, x, Pp, Pi, Pd, bc, lag
):  # pragma: no cover - numba
    """x = one forward Gauss-Seidel sweep from x = 0; bc = P^T (b - A x).

    From a zero guess the sweep reads only the strictly lower part of each row,
    x_i = (b_i - sum_{j<i} a_ij x_j) / a_ii, and leaves the residual
    b_i - sum_j a_ij x_j = -sum_{j>i} a_ij x_j (the rest cancels by construction).
    The residual of row k needs x up to k + bandwidth, so it is formed `lag`
    (>= the bandwidth) rows behind the sweep, while row k is still in cache: A is
    read from memory once.  The residual is restricted as it is formed (row k
    of P scattered), never stored.  Unsigned indices spare numba's
    negative-index test.
    """
    n = indptr.size - 1
    bc[:] = 0.0
    for i in range(n + lag):
        if i < n:
            s = b[i]
            for p in range(np.uint64(indptr[i]), np.uint64(diag[i])):
                s -= data[p] * x[np.uint64(indices[p])]
            x[i] = s * dinv[i]
        k = i - lag
        if k >= 0:
            r = 0.0
            for p in range(np.uint64(diag[k] + 1), np.uint64(indptr[k + 1])):
                r -= data[p] * x[np.uint64(indices[p])]
            for q in range(np.uint64(Pp[k]), np.uint64(Pp[k + 1])):
                bc[np.uint64(Pi[q])] += Pd[q] * r


@njit(cache=True)
def _correct_and_smooth(
    indptr, indices, data, dinv, b, x, Pp, Pi, Pd, xc, lag
):  # pragma: no cover - numba
    """x += P xc, then one backward Gauss-Seidel sweep (the adjoint of the forward one).

    The sweep of row i reads x down to i - bandwidth, so the correction runs
    `lag` rows ahead of it, in one pass.
    """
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


class _SymmetricAMG(Preconditioner):
    """One SA V-cycle on a symmetric :math:`B = S A`, in numba, with preallocated vectors.

    Per level: a forward Gauss-Seidel sweep from zero fused with the residual and
    its restriction by :math:`P^T` (one pass over :math:`A_l`), the coarse
    correction, a backward sweep; the coarsest level is solved by a dense
    pseudo-inverse.  Forward and backward sweeps are adjoint and :math:`R = P^T`,
    so :math:`M_B^{-1}` is symmetric: :math:`M_A^{-T} = S M_B^{-1}` is applied as
    ``sign * vcycle(r)``.  The work vectors make one object unsafe to share
    between threads.
    """

    def __init__(self, levels, coarse, sign) -> None:
        super().__init__("amg", levels[0][0].shape[0], bool(np.all(sign == sign[0])))
        self.levels, self.coarse, self.sign = levels, coarse, sign
        n = [lvl[0].shape[0] for lvl in levels] + [coarse.shape[0]]
        self._x = [np.empty(k) for k in n]
        self._b = [np.empty(k) for k in n]

    def sign_symmetric(self, signs: np.ndarray) -> bool:
        return bool(np.array_equal(signs, self.sign))

    def _cycle(self, b0: np.ndarray, out: np.ndarray) -> np.ndarray:
        xs, bs = [out, *self._x[1:]], [b0, *self._b[1:]]
        for k, (A, diag, dinv, P, lag) in enumerate(self.levels):
            _smooth_and_restrict(
                A.indptr, A.indices, A.data, diag, dinv, bs[k], xs[k],
                P.indptr, P.indices, P.data, bs[k + 1], lag,
            )  # fmt: skip
        np.dot(self.coarse, bs[-1], out=xs[-1])
        for k in range(len(self.levels) - 1, -1, -1):
            A, _, dinv, P, lag = self.levels[k]
            _correct_and_smooth(
                A.indptr, A.indices, A.data, dinv, bs[k], xs[k], P.indptr, P.indices, P.data,
                xs[k + 1], lag,
            )  # fmt: skip
        return out

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._cycle(np.multiply(self.sign, r, out=self._b[0]), out)

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.copyto(self._b[0], r)
        self._cycle(self._b[0], out)
        out *= self.sign
        return out


def _symmetric_levels(ml) -> list | None:
    """(A, diagonal positions, 1/diagonal, P, bandwidth) per level, sorted CSR; None if a
    diagonal entry is missing or not positive (then PyAMG's own cycle is used)."""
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
        levels.append((A, diag, 1.0 / d, P, int(_bandwidth(A.indptr, A.indices))))
    return levels


@PRECONDITIONERS.register("amg")
def build_amg(A: object, *, max_coarse: int = 100, sweeps: int = 1) -> Preconditioner:
    """Smoothed-aggregation AMG (PyAMG [3]_), one V-cycle from a zero guess.

    Symmetric :math:`B`: one forward Gauss-Seidel sweep before and one backward
    sweep after each coarse correction, :math:`R = P^T` (a symmetric operator,
    so :math:`M_B^{-T} = M_B^{-1}`), run by :class:`_SymmetricAMG`.  The set-up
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
    """
    import pyamg
    from pyamg.util.linalg import approximate_spectral_radius

    A = as_square_csr(A)
    sign = _diagonal_signs(A, "amg")
    B = _row_scaled(A, sign)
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
        levels = _symmetric_levels(ml)
        Ac = ml.levels[-1].A.toarray()
        coarse = scipy.linalg.pinv(Ac)
        coarse = 0.5 * (coarse + coarse.T)  # pinv of a symmetric matrix, symmetric to round-off
        if levels is not None and levels:
            return _SymmetricAMG(levels, coarse, sign)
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
        omega = (4.0 / 3.0) / approximate_spectral_radius(_row_scaled(Al, 1.0 / Al.diagonal()))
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
