"""Small dense symmetric kernels for the wall fits of the pressure space (numba).

Every fitted wall row solves a least-squares normal system of 3 to 10 unknowns and
first tests its condition number from the extreme eigenvalues.  LAPACK through numba
(``eigvalsh`` then ``solve``) spent about 9 us a row on a 10 x 10 system, most of it
in the calls' workspace queries and copies rather than arithmetic (about 2,000 flops);
at the 3D dam break's 15,680 fits a step that was the fits' whole cost.  Here:

* :func:`well_conditioned`: Householder reduction to tridiagonal form (LAPACK's
  ``dsytrd``), the largest eigenvalue by bisection on the Sturm sequence and the
  smallest tested against it by one more Sturm count (Golub & Van Loan, Matrix
  Computations, 4th ed., 8.3.1 and 8.4.1);
* :func:`cholesky_solve`: M = L L^T and two triangular solves (the matrix is
  positive definite once its condition number has passed the test).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["cholesky_solve", "sturm_count", "tridiagonal", "well_conditioned"]


@njit(cache=True)
def well_conditioned(M: np.ndarray, maxcond: float, work: np.ndarray) -> bool:
    """Whether the symmetric `M` (m, m) is positive definite with condition number
    lambda_max / lambda_min <= `maxcond`; `work` (m + 2, m) is overwritten.

    M is reduced to a tridiagonal T (:func:`tridiagonal`), lambda_max found by
    bisection on T's Sturm count to 2^-40 of itself, and the test is that no
    eigenvalue lies below lambda_max / maxcond: one more Sturm count (Sylvester's
    law of inertia), not a second bisection.
    """
    m = M.shape[0]
    d, e = tridiagonal(M, work)
    lo, hi = d[0], d[0]  # lambda_max >= max_i T_ii, <= Gershgorin's bound
    for i in range(m):
        r = (abs(e[i - 1]) if i > 0 else 0.0) + (abs(e[i]) if i < m - 1 else 0.0)
        lo = max(lo, d[i])
        hi = max(hi, d[i] + r)
    if not hi > 0.0:
        return False
    for _ in range(200):
        if hi - lo <= 2.0**-40 * hi:
            break
        mid = 0.5 * (lo + hi)
        if sturm_count(d, e, mid) == m:
            hi = mid
        else:
            lo = mid
    return lo > 0.0 and sturm_count(d, e, hi / maxcond) == 0


@njit(cache=True)
def tridiagonal(M: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(diagonal d (m,), subdiagonal e (m,), e[m - 1] = 0) of a tridiagonal matrix
    similar to the symmetric `M` (m, m), by Householder reflections; views of
    `work` (m + 2, m), which is overwritten."""
    m = M.shape[0]
    A = work[:m]
    d = work[m]
    e = work[m + 1]
    A[:, :] = M
    e[:] = 0.0
    for k in range(m - 2):  # reflect column k below the subdiagonal to zero
        norm = 0.0
        for i in range(k + 1, m):
            norm += A[i, k] * A[i, k]
        norm = np.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if A[k + 1, k] >= 0.0 else norm
        # v = x - alpha e_1 in A[k+1:, k] (normalised), H = I - 2 v v^T
        A[k + 1, k] -= alpha
        vn = 0.0
        for i in range(k + 1, m):
            vn += A[i, k] * A[i, k]
        vn = np.sqrt(vn)
        for i in range(k + 1, m):
            A[i, k] /= vn
        # p = A22 v into d[k+1:], then w = p - (v . p) v; A22 -= 2 (v w^T + w v^T)
        vp = 0.0
        for i in range(k + 1, m):
            s = 0.0
            for j in range(k + 1, m):
                s += A[i, j] * A[j, k]
            d[i] = s
            vp += A[i, k] * s
        for i in range(k + 1, m):
            d[i] -= vp * A[i, k]
        for i in range(k + 1, m):
            for j in range(k + 1, m):
                A[i, j] -= 2.0 * (A[i, k] * d[j] + d[i] * A[j, k])
        e[k] = alpha
    for i in range(m):
        d[i] = A[i, i]
    if m > 1:
        e[m - 2] = A[m - 1, m - 2]
    return d, e


@njit(cache=True)
def sturm_count(d: np.ndarray, e: np.ndarray, x: float) -> int:
    """How many eigenvalues of the tridiagonal (d, e) lie below `x`: the negative
    pivots of T - x I = L D L^T (Sylvester's law of inertia)."""
    tiny = np.finfo(np.float64).tiny
    count = 0
    q = 1.0
    for i in range(d.size):
        q = d[i] - x - (e[i - 1] * e[i - 1] / q if i > 0 else 0.0)
        if q == 0.0:
            q = -tiny
        if q < 0.0:
            count += 1
    return count


@njit(cache=True)
def cholesky_solve(M: np.ndarray, b: np.ndarray, L: np.ndarray, out: np.ndarray) -> bool:
    """out = M^-1 b for a symmetric positive definite `M` (m, m), read from its lower
    triangle, by M = L L^T (`L` (m, m) overwritten); False if a pivot is not positive."""
    m = M.shape[0]
    for i in range(m):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(m):  # L z = b
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T out = z
        s = out[i]
        for k in range(i + 1, m):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return True
