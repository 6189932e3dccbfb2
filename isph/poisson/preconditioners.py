"""Preconditioners for the pressure Poisson system: none, jacobi, ilu, ic (amg: :mod:`.amg`).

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

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit

from ..errors import InputError, SingularSystemError
from ..registry import Registry
from .symmetry import is_symmetric, row_scaled

PRECONDITIONERS: Registry[Callable[..., Preconditioner]] = Registry(
    "preconditioner", argument="preconditioner"
)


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


class Embedded(Preconditioner):
    """A preconditioner built on one set of unknowns applied to another that shares
    most of them: :math:`M^{-1} = E^T M_0^{-1} E + J`.

    :math:`E` takes the unknowns kept from the old set to their old positions (zero
    on the old unknowns that left), :math:`M_0^{-1}` is the old preconditioner and
    :math:`J` Jacobi, :math:`1 / a_{ii}`, on the unknowns that are new.  A principal
    part of a symmetric positive :math:`M_0^{-1}` is symmetric positive, so CG can
    use it; the transpose is :math:`E^T M_0^{-T} E + J`.

    Parameters
    ----------
    inner : Preconditioner
        :math:`M_0^{-1}`, built on the unknowns `old`.
    new, old : ndarray of int
        The unknowns' labels (particle ids) now and when `inner` was built.
    diagonal : ndarray
        diag A of the current matrix (its entries on the new unknowns are used).
    """

    def __init__(
        self, inner: Preconditioner, new: np.ndarray, old: np.ndarray, diagonal: np.ndarray
    ) -> None:
        super().__init__(inner.name, new.size, inner.symmetric)
        self.inner = inner
        order = np.argsort(old, kind="stable")
        at = np.searchsorted(old[order], new)
        at = np.minimum(at, old.size - 1)
        kept = old[order][at] == new
        self.kept, self.where = np.flatnonzero(kept), order[at[kept]]
        self.fresh = np.flatnonzero(~kept)
        d = diagonal[self.fresh]
        if np.any(d == 0):
            raise InputError("Embedded: a new unknown has a zero diagonal entry")
        self.dinv = 1.0 / d
        self._r, self._y = np.zeros(old.size), np.empty(old.size)

    @property
    def changed(self) -> int:
        """Unknowns new or gone against the old set."""
        return int(self.fresh.size + self._r.size - self.kept.size)

    def _apply(self, r: np.ndarray, out: np.ndarray, transpose: bool) -> np.ndarray:
        self._r[self.where] = r[self.kept]
        (self.inner.rmatvec_into if transpose else self.inner.matvec_into)(self._r, self._y)
        self._r[self.where] = 0.0  # zero again for the next call (the gone stay zero)
        out[self.kept] = self._y[self.where]
        out[self.fresh] = r[self.fresh] * self.dinv
        return out

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._apply(r, out, False)

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._apply(r, out, True)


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


def diagonal_signs(A: sp.csr_array, name: str) -> np.ndarray:
    """sign(diag A) as floats; a zero diagonal entry is an error naming the row."""
    d = A.diagonal()
    zero = np.flatnonzero(d == 0)
    if zero.size:
        raise InputError(
            f"preconditioner={name!r} needs a non-zero diagonal; A[{zero[0]}, {zero[0]}] == 0 "
            f"(row {zero[0]}, {zero.size} zero diagonal entries in all)"
        )
    return np.sign(d)


@PRECONDITIONERS.register("none")
def build_identity(A: object) -> Preconditioner:
    """No preconditioning, :math:`M = I`."""
    return _Diagonal("none", None, as_square_csr(A).shape[0])


@PRECONDITIONERS.register("jacobi")
def build_jacobi(A: object) -> Preconditioner:
    """Jacobi (diagonal) preconditioner, :math:`M = \\operatorname{diag}(A)` [1]_ §10.2."""
    A = as_square_csr(A)
    diagonal_signs(A, "jacobi")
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
    sign = diagonal_signs(A, "ic")
    B = row_scaled(A, sign)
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
