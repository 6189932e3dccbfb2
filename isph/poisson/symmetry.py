"""Symmetry tests of sparse matrices, and their row scaling by signs.

The Krylov layer takes its fast paths (QMR's sign-symmetric form, CG) only for a
system that is symmetric up to the signs of its rows; these are the tests it and
the preconditioners use.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

__all__ = ["is_sign_symmetric", "is_symmetric", "row_scaled", "sign_scaled"]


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
    B = row_scaled(A, s) if signs is not None else A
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


def row_scaled(A: sp.csr_array, s: np.ndarray) -> sp.csr_array:
    """B = diag(s) A without a sparse product (one numba pass over the data)."""
    data = np.empty_like(A.data)
    _scale_rows(A.indptr, A.data, np.asarray(s, dtype=np.float64), data)
    return sp.csr_array((data, A.indices.copy(), A.indptr.copy()), shape=A.shape)


def sign_scaled(A: sp.csr_array, sign: np.ndarray) -> sp.csr_array:
    """B = diag(sign) A for diagonal signs (+-1): `A` itself when every sign is +1 (no
    copy: a preconditioner that keeps B then shares the caller's matrix, which is what
    keeps a 3D step's two AMG hierarchies at one copy of their matrices each)."""
    return A if bool((sign > 0).all()) else row_scaled(A, sign)


@njit(cache=True)
def _scale_rows(indptr, data, s, out):  # pragma: no cover - numba
    for i in range(indptr.size - 1):
        for p in range(indptr[i], indptr[i + 1]):
            out[p] = s[i] * data[p]
