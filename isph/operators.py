"""SPH differential operators as per-pair weights on a neighbour list.

Every operator here is returned as *weights* on the stored pairs of a
:class:`~isph.neighbours.NeighbourList` (self pair included), such that

    (D u)_i = sum_j w_ij u_j,       w_ii = -sum_{j != i} w_ij,

so constants are annihilated exactly and the same weights serve as sparse-matrix
rows (Neumann conditions, the consistent Laplacian) and as a fast contraction
(:func:`apply_weights`).

Operators
---------
``kernel_gradient_factor``
    F_ij with grad_i W_ij = F_ij (x_i - x_j), F_ij = (1/(h_ij r_ij)) dW/dR.
``corrected_gradient_weights``
    Kernel gradient with the renormalisation matrix of Bonet & Lok (1999),
    *Comput. Methods Appl. Mech. Engrg.* 180:97-115:

        grad u_i = sum_j V_j (u_j - u_i) B_i^{-1} grad_i W_ij,
        B_i = sum_j V_j grad_i W_ij (x_j - x_i)^T,

    exact for linear fields on any non-degenerate neighbourhood.
``least_squares_weights``
    Gradient and Laplacian from a kernel-weighted least-squares fit of a
    quadratic Taylor polynomial (generalised finite differences: Liszka &
    Orkisz 1980, *Comput. Struct.* 11:83-95; Benito, Urena & Gavete 2001,
    *Adv. Eng. Softw.* 32:941-953):

        min_a sum_j omega_ij (u_j - u_i - P(x_j - x_i) . a)^2,
        omega_ij = V_j W_ij,  P = [xi_1..xi_d, xi_a xi_b (a <= b, 1/2 on a == b)],

    exact for quadratic fields, including next to boundaries where the kernel
    support is truncated; one small (d + d(d+1)/2)^2 SPD solve per particle.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .arguments import as_field, as_indices
from .config import threads_for
from .errors import NeighbourError, particle_list
from .kernels import Kernel, get_kernel, kernel_value
from .neighbours import NeighbourList, find_neighbours

__all__ = [
    "apply_weights",
    "corrected_gradient_weights",
    "divergence",
    "gradient",
    "interpolate",
    "kernel_gradient_factor",
    "kernel_sums",
    "least_squares_weights",
    "neighbour_range",
    "neumann_laplacian_weights",
    "shepard_sum",
    "small_adjugate",
]


def kernel_gradient_factor(nl: NeighbourList, kernel: str | Kernel = "quartic") -> np.ndarray:
    """F_ij = (1/(h_ij r_ij)) dW/dR for every stored pair (0 on the self pair).

    ``grad_i W_ij = F_ij * nl.dx[p]``.
    """
    threads_for(nl.nnz)
    bounds, _, dw = get_kernel(kernel).table(nl.dim)
    out = np.empty(nl.nnz)
    _gradient_factor(nl.indptr, nl.indices, nl.r, nl.h, nl.dim, bounds, dw, out)
    return out


@njit(cache=True, parallel=True)
def _gradient_factor(indptr, indices, r, h, dim, bounds, dw, out):
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i or r[p] == 0.0:
                out[p] = 0.0
                continue
            hij = 0.5 * (h[i] + h[j])
            out[p] = kernel_value(r[p] / hij, bounds, dw) / (hij ** (dim + 1) * r[p])


def corrected_gradient_weights(
    nl: NeighbourList,
    volume: float | np.ndarray,
    kernel: str | Kernel = "quartic",
    *,
    rows: np.ndarray | None = None,
    degenerate: np.ndarray | None = None,
) -> np.ndarray:
    """Bonet-Lok corrected gradient weights, shape (nnz, d); see the module docstring.

    `rows` (bool (n,)) restricts the work to those particles (other rows zero).
    `degenerate` (bool (n,)), if given, is or-ed with the rows whose B_i is
    singular (their weights are zero) instead of raising.

    Raises
    ------
    NeighbourError
        If B_i is singular (too few or collinear neighbours); names the particle.
    """
    v = as_field(volume, nl.n, "volume", positive=True)
    threads_for(nl.nnz)
    F = kernel_gradient_factor(nl, kernel)
    out = np.empty((nl.nnz, nl.dim))
    status = np.zeros(nl.n, dtype=np.int8)
    todo = np.ones(nl.n, dtype=np.bool_) if rows is None else np.asarray(rows, dtype=np.bool_)
    _corrected_gradient(nl.indptr, nl.indices, nl.dx, F, v, todo, out, status)
    _report_degenerate(status, nl, "the corrected SPH gradient", degenerate)
    return out


@njit(cache=True, parallel=True)
def _corrected_gradient(indptr, indices, dx, F, v, todo, out, status):
    d = dx.shape[1]
    n = indptr.shape[0] - 1
    chunk = 512  # rows per task: scratch is allocated per chunk, not per particle
    for ch in prange((n + chunk - 1) // chunk):
        B = np.empty((d, d))
        Binv = np.empty((d, d))
        diag = np.empty(d)
        for i in range(ch * chunk, min(n, (ch + 1) * chunk)):
            if not todo[i]:
                for p in range(indptr[i], indptr[i + 1]):
                    for a in range(d):
                        out[p, a] = 0.0
                continue
            B[:] = 0.0
            for p in range(indptr[i], indptr[i + 1]):
                w = v[indices[p]] * F[p]
                for a in range(d):
                    for b in range(d):
                        # V_j grad_i W_ij (x_j - x_i)^T, with x_j - x_i = -dx
                        B[a, b] -= w * dx[p, a] * dx[p, b]
            scale = 0.0
            for a in range(d):
                scale += abs(B[a, a])
            # determinant and inverse by cofactors (d <= 3): LAPACK's LU costs more
            # than the whole row for a 2 x 2 or 3 x 3 matrix
            det = small_adjugate(B, Binv)
            if scale == 0.0 or not abs(det) > 1e-10 * (scale / d) ** d:
                status[i] = 1
                for p in range(indptr[i], indptr[i + 1]):
                    for a in range(d):
                        out[p, a] = 0.0
                continue
            for a in range(d):
                diag[a] = 0.0
                for b in range(d):
                    Binv[a, b] /= det
            self_p = -1
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                if j == i:
                    self_p = p
                    continue
                w = v[j] * F[p]
                for a in range(d):
                    s = 0.0
                    for b in range(d):
                        s += Binv[a, b] * dx[p, b]
                    out[p, a] = w * s
                    diag[a] -= out[p, a]
            for a in range(d):
                out[self_p, a] = diag[a]


@njit(cache=True)
def small_adjugate(M, out):
    """adj(M) into `out` for a 1 x 1, 2 x 2 or 3 x 3 matrix; returns det(M).

    M^-1 = adj(M) / det(M): cofactors beat LAPACK's LU for matrices this small.
    """
    d = M.shape[0]
    if d == 1:
        out[0, 0] = 1.0
        return M[0, 0]
    if d == 2:
        out[0, 0], out[0, 1] = M[1, 1], -M[0, 1]
        out[1, 0], out[1, 1] = -M[1, 0], M[0, 0]
        return M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    for a in range(3):
        a1, a2 = (a + 1) % 3, (a + 2) % 3
        for b in range(3):
            b1, b2 = (b + 1) % 3, (b + 2) % 3
            out[b, a] = M[a1, b1] * M[a2, b2] - M[a1, b2] * M[a2, b1]  # cofactor C_ab, transposed
    return M[0, 0] * out[0, 0] + M[0, 1] * out[1, 0] + M[0, 2] * out[2, 0]


def least_squares_weights(
    nl: NeighbourList,
    volume: float | np.ndarray,
    kernel: str | Kernel = "quartic",
    *,
    order: int = 2,
    rows: np.ndarray | None = None,
    degenerate: np.ndarray | None = None,
) -> np.ndarray:
    """Gradient and Laplacian weights of the least-squares Taylor fit.

    Parameters
    ----------
    order : {1, 2}
        Degree of the fitted polynomial: 2 (exact for quadratics, gives the
        Laplacian) or 1 (exact for linear fields; gradient only, Laplacian 0),
        the more robust choice on one-sided neighbourhoods.
    rows : bool array (n,), optional
        Particles to compute; the weights of other rows are zero.
    degenerate : bool array (n,), optional
        If given, or-ed with the rows whose fit is singular (zero weights)
        instead of raising.

    Returns
    -------
    ndarray, shape (nnz, d + 1)
        Columns 0..d-1: gradient components; column d: Laplacian.

    Raises
    ------
    NeighbourError
        If a particle's neighbourhood cannot determine the polynomial (too few
        neighbours, or all on a line/plane); names the particle.
    """
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2; got {order!r}")
    return _fit(nl, volume, kernel, order, rows, None, degenerate)[0]


def neumann_laplacian_weights(
    nl: NeighbourList,
    volume: float | np.ndarray,
    kernel: str | Kernel,
    normals: np.ndarray,
    rows: np.ndarray,
    degenerate: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Laplacian rows at Neumann particles from a fit constrained by n . grad u = g.

    At a boundary particle the quadratic fit is solved under the equality
    constraint n_i . grad u_i = g_i (a Lagrange multiplier), and the PDE is
    collocated there:

        sum_j w_ij u_j = f_i + c_i g_i,

    which keeps the row a (diagonally dominant) Laplacian row instead of a
    one-sided derivative row, the robust way to impose Neumann conditions in
    generalised finite differences (Benito et al. 2001).  Exact for quadratic
    fields with exact g.

    Returns
    -------
    weights : ndarray (nnz,)
        Row weights (zero outside `rows`).
    coefficient : ndarray (n,)
        c_i, the factor of g_i on the right-hand side.
    """
    out, gcoef, _ = _fit(nl, volume, kernel, 2, rows, normals, degenerate)
    return np.ascontiguousarray(out[:, nl.dim]), gcoef


#: the least-squares fit's work per pair (its normal equations, then its weights) in
#: units of a pair sum's, for the parallel threshold (:func:`isph.config.threads_for`)
FIT_COST = 8


def _fit(nl, volume, kernel, order, rows, normals, degenerate=None):
    """Run the fit; a degenerate row raises, or is flagged in `degenerate` if given."""
    v = as_field(volume, nl.n, "volume", positive=True)
    threads_for(nl.nnz * FIT_COST)
    kappa = get_kernel(kernel).support
    # the rows outside `rows` keep these zeros (the kernel skips them)
    out = np.zeros((nl.nnz, nl.dim + 1))
    gcoef = np.zeros(nl.n)
    status = np.zeros(nl.n, dtype=np.int8)
    todo = np.ones(nl.n, dtype=np.bool_) if rows is None else np.asarray(rows, dtype=np.bool_)
    # no normals: an empty array (the kernel then skips the constraint for every row)
    nrm = np.zeros((0, nl.dim)) if normals is None else np.ascontiguousarray(normals)
    _least_squares(
        nl.indptr, nl.indices, nl.dx, nl.r, nl.h, v, kappa, order, todo, nrm, out, gcoef, status
    )
    _report_degenerate(status, nl, "the least-squares (consistent) operator", degenerate)
    return out, gcoef, status


@njit(cache=True, inline="always")
def _basis(dx, p, hi, d, order, P):
    """Taylor basis at xi = (x_j - x_i)/h_i: linear terms, then xi_a xi_b (a <= b)."""
    for a in range(d):
        P[a] = -dx[p, a] / hi
    if order == 2:
        k = d
        for a in range(d):
            for b in range(a, d):
                P[k] = P[a] * P[b] * (0.5 if a == b else 1.0)
                k += 1


@njit(cache=True, inline="always")
def _fit_weight(vj, q, kappa):
    """V_j (1 - q/kappa)^4 (1 + 4 q/kappa): the Wendland C2 profile over the support.

    The fit needs a weight that is positive over the whole kernel support; the
    Liu quartic itself is negative for R > 1.696 and would shrink the stencil
    to 1.7 h (too few neighbours on random clouds and in 3D corners).
    """
    s = q / kappa
    if s >= 1.0:
        return 0.0
    t = 1.0 - s
    return vj * t * t * t * t * (1.0 + 4.0 * s)


@njit(cache=True, inline="always")
def _is_square_term(a, d):
    """1 if basis term a (>= d) is a square xi_b^2/2, i.e. part of the Laplacian."""
    k = d
    for b in range(d):
        if a == k:
            return 1.0
        k += d - b
    return 0.0


@njit(cache=True, parallel=True)
def _least_squares(indptr, indices, dx, r, h, v, kappa, order, todo, normals, out, gcoef, status):
    d = dx.shape[1]
    m = d + d * (d + 1) // 2 if order == 2 else d
    n = indptr.shape[0] - 1
    longest = 0
    for i in range(n):
        longest = max(longest, indptr[i + 1] - indptr[i])
    with_normals = normals.shape[0] > 0
    chunk = 512  # rows per task: scratch is allocated per chunk, not per particle
    for ch in prange((n + chunk - 1) // chunk):
        M = np.empty((m, m))
        E = np.empty((m, d + 1))
        P = np.empty(m)
        acc = np.empty(d + 1)
        # the fit weight and basis of every neighbour, kept from the normal equations
        # for the weights (one kernel and basis evaluation per pair)
        Pk = np.empty((longest, m))
        omk = np.empty(longest)
        for i in range(ch * chunk, min(n, (ch + 1) * chunk)):
            if not todo[i]:
                continue  # `out` comes zeroed
            hi = h[i]
            p0 = indptr[i]
            M[:] = 0.0
            for p in range(p0, indptr[i + 1]):
                j = indices[p]
                if j == i:
                    continue
                om = _fit_weight(v[j], r[p] / (0.5 * (hi + h[j])), kappa)
                _basis(dx, p, hi, d, order, P)
                k = p - p0
                omk[k] = om
                for a in range(m):
                    Pk[k, a] = P[a]
                    opa = om * P[a]
                    for b in range(a + 1):  # the lower triangle: all the Cholesky reads
                        M[a, b] += opa * P[b]
            # right-hand sides: the gradient components and the Laplacian (sum of xi_a^2/2)
            E[:] = 0.0
            for a in range(d):
                E[a, a] = 1.0
            if order == 2:
                k = d
                for a in range(d):
                    for b in range(a, d):
                        if a == b:
                            E[k, d] = 1.0
                        k += 1
            if not _cholesky_solve(M, E):
                status[i] = 1
                for p in range(indptr[i], indptr[i + 1]):
                    for c in range(d + 1):
                        out[p, c] = 0.0
                continue
            nn = 0.0
            if with_normals:
                for a in range(d):
                    nn += normals[i, a] * normals[i, a]
            if order == 2 and nn > 0.0:
                # Fit under n . grad u = g (Lagrange): a = Z b - beta' Z c with c = (n, 0),
                # Z c = sum_a n_a Z e_a, so the Laplacian column becomes z_e - beta z_c and
                # the known g moves to the right-hand side with coefficient -beta / h.
                zc_dot_c = 0.0
                zc_dot_e = 0.0
                for a in range(m):
                    zc = 0.0
                    for b in range(d):
                        zc += normals[i, b] * E[a, b]
                    if a < d:
                        zc_dot_c += normals[i, a] * zc
                    else:
                        zc_dot_e += _is_square_term(a, d) * zc
                beta = zc_dot_e / zc_dot_c
                for a in range(m):
                    zc = 0.0
                    for b in range(d):
                        zc += normals[i, b] * E[a, b]
                    E[a, d] -= beta * zc
                gcoef[i] = -beta / hi
            acc[:] = 0.0
            self_p = -1
            for p in range(p0, indptr[i + 1]):
                if indices[p] == i:
                    self_p = p
                    continue
                k = p - p0
                w_grad, w_lap = omk[k] / hi, omk[k] / (hi * hi)
                for c in range(d + 1):
                    s = 0.0
                    for a in range(m):
                        s += Pk[k, a] * E[a, c]
                    s *= w_grad if c < d else w_lap
                    out[p, c] = s
                    acc[c] += s
            for c in range(d + 1):
                out[self_p, c] = -acc[c]


@njit(cache=True)
def _cholesky_solve(M, E):
    """Solve M X = E in place (X overwrites E) for a small SPD M; False if M is singular.

    Reads and overwrites the lower triangle of M only (L, with L L^T = M).  Each
    pivot is inverted once (m divisions, not m^2 / 2 + 2 m k), and the
    substitutions run over all k right-hand sides row by row.
    """
    m = M.shape[0]
    k = E.shape[1]
    tr = 0.0
    for a in range(m):
        tr += M[a, a]
    if not tr > 0.0:
        return False
    tol = 1e-11 * tr / m
    for a in range(m):
        s = M[a, a]
        for q in range(a):
            s -= M[a, q] * M[a, q]
        if s <= tol:
            return False
        M[a, a] = np.sqrt(s)
        inv = 1.0 / M[a, a]
        for b in range(a + 1, m):
            t = M[b, a]
            for q in range(a):
                t -= M[b, q] * M[a, q]
            M[b, a] = t * inv
    for a in range(m):  # forward: L Y = E
        inv = 1.0 / M[a, a]
        for c in range(k):
            t = E[a, c]
            for q in range(a):
                t -= M[a, q] * E[q, c]
            E[a, c] = t * inv
    for a in range(m - 1, -1, -1):  # backward: L^T X = Y
        inv = 1.0 / M[a, a]
        for c in range(k):
            t = E[a, c]
            for q in range(a + 1, m):
                t -= M[q, a] * E[q, c]
            E[a, c] = t * inv
    return True


def _report_degenerate(
    status: np.ndarray, nl: NeighbourList, what: str, degenerate: np.ndarray | None
) -> None:
    """Flag degenerate rows in `degenerate`, or raise naming them."""
    if degenerate is not None:
        degenerate |= status.astype(bool)
        return
    bad = np.flatnonzero(status)
    if bad.size:
        counts = nl.counts()[bad[:3]]
        have = ", ".join(str(int(c)) for c in counts) + (", ..." if bad.size > 3 else "")
        raise NeighbourError(
            f"points: {what} cannot be built at {particle_list(bad)}: too few or too "
            f"aligned neighbours in the support (neighbour counts {have}); increase h or "
            "check the particle set",
            bad,
        )


def apply_weights(
    nl: NeighbourList, weights: np.ndarray, u: np.ndarray, rows: np.ndarray | None = None
) -> np.ndarray:
    """Contract pair weights with a field: out_i = sum_j w_ij u_j.

    `weights` (nnz,) or (nnz, k); `u` (n,) or (n, k') -> (n,), (n, k) or (n, k, k').
    `rows` (bool mask (n,) or indices, optional): contract only these rows, the
    others 0 (the cost of the rows, not of the whole list).
    """
    # a column slice of a fit's weights is contracted where it lies (its copy cost
    # as much as the contraction)
    w = _as_rows(weights, nl.nnz)
    uu = _as_rows(u, nl.n)
    out = np.zeros((nl.n, w.shape[1], uu.shape[1]))
    if rows is None and w.shape[1] == 1 and uu.shape[1] == 1:
        threads_for(nl.nnz)
        _contract_scalar(nl.indptr, nl.indices, w[:, 0], uu[:, 0], out)
    else:
        idx = np.arange(nl.n) if rows is None else as_indices(rows, nl.n, "rows")
        threads_for(idx.size * max(1, nl.nnz // max(1, nl.n)))
        _contract_rows(nl.indptr, nl.indices, w, uu, idx, out)
    shape = (nl.n, *weights.shape[1:], *np.shape(u)[1:])
    return out.reshape(shape)


def _as_rows(a: np.ndarray, n: int) -> np.ndarray:
    """`a` as float64 (n, k), a view where it can be (a strided 2D array stays strided)."""
    a = np.asarray(a, dtype=np.float64)
    return a if a.ndim == 2 and a.shape[0] == n else a.reshape(n, -1)


@njit(cache=True, parallel=True)
def _contract_scalar(indptr, indices, w1, u1, out):
    """out[i, 0, 0] += sum_p w1[p] u1[j_p]: scalar weights and field, the sum kept in a
    register, and unsigned indices spare numba's negative-index test (2.5x faster than
    the general loop at n = 2,500 and 1e5)."""
    for i in prange(indptr.shape[0] - 1):
        s = 0.0
        for p in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s += w1[p] * u1[np.uint64(indices[p])]
        out[i, 0, 0] += s


@njit(cache=True, parallel=True)
def _contract_rows(indptr, indices, w, u, rows, out):
    """out[i, a, b] += sum_p w[p, a] u[j_p, b] over the pairs p of each row i in `rows`."""
    for q in prange(rows.shape[0]):
        i = rows[q]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            for a in range(w.shape[1]):
                for b in range(u.shape[1]):
                    out[i, a, b] += w[p, a] * u[j, b]


def gradient(nl: NeighbourList, weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Gradient of a scalar field (n,) -> (n, d) with gradient weights (nnz, d)."""
    return apply_weights(nl, weights, u)


def divergence(nl: NeighbourList, weights: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Divergence of a vector field (n, d) -> (n,) with gradient weights (nnz, d)."""
    return np.einsum("iaa->i", apply_weights(nl, weights, u))


def kernel_sums(
    nl: NeighbourList,
    volume: float | np.ndarray,
    kernel: str | Kernel = "quartic",
    contributes: np.ndarray | None = None,
    kgf: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Concentration gradient and position divergence from plain kernel sums.

        grad C_i = sum_j V_j grad_i W_ij,      div r_i = -sum_j V_j (x_i - x_j) . grad_i W_ij,

    over the neighbours j with ``contributes[j]`` (all by default; `kgf`, the
    :func:`kernel_gradient_factor` of `nl` if the caller has it).  grad C
    drives Fickian particle shifting (Lind et al. 2012); div r (~ d inside the
    fluid, ~ d/2 at a free surface) detects free surfaces (Lee et al. 2008).

    Returns
    -------
    grad_c : ndarray (n, d)
    div_r : ndarray (n,)
    """
    v = as_field(volume, nl.n, "volume", positive=True)
    threads_for(nl.nnz)
    F = kernel_gradient_factor(nl, kernel) if kgf is None else kgf
    use = (
        np.ones(nl.n, dtype=np.bool_) if contributes is None else np.asarray(contributes, np.bool_)
    )
    grad_c = np.zeros((nl.n, nl.dim))
    div_r = np.zeros(nl.n)
    _kernel_sums(nl.indptr, nl.indices, nl.dx, F, v, use, grad_c, div_r)
    return grad_c, div_r


@njit(cache=True, parallel=True)
def _kernel_sums(indptr, indices, dx, F, v, use, grad_c, div_r):
    d = dx.shape[1]
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i or not use[j]:
                continue
            s = 0.0
            for a in range(d):
                g = F[p] * dx[p, a]  # grad_i W_ij
                grad_c[i, a] += v[j] * g
                s += dx[p, a] * g
            div_r[i] -= v[j] * s


def shepard_sum(
    nl: NeighbourList, volume: float | np.ndarray, kernel: str | Kernel = "quartic"
) -> np.ndarray:
    """The particle concentration C_i = sum_j V_j W_ij, self pair included.

    1 up to the kernel's lattice error where the support is full and the particles
    evenly spread; above 1 where they crowd, below where they thin out or the
    support is cut (a free surface).
    """
    v = as_field(volume, nl.n, "volume", positive=True)
    threads_for(nl.nnz)
    bounds, w, _ = get_kernel(kernel).table(nl.dim)
    out = np.zeros(nl.n)
    _shepard(nl.indptr, nl.indices, nl.r, nl.h, nl.dim, bounds, w, v, out)
    return out


@njit(cache=True, parallel=True)
def _shepard(indptr, indices, r, h, dim, bounds, w, v, out):
    for i in prange(indptr.shape[0] - 1):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            hij = 0.5 * (h[i] + h[j])
            s += v[j] * kernel_value(r[p] / hij, bounds, w) / hij**dim
        out[i] = s


def neighbour_range(nl: NeighbourList, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min_j u_j, max_j u_j) over every row's neighbours j, the particle itself
    included: each (n,) for `u` (n,), (n, k) componentwise for `u` (n, k)."""
    uu = np.ascontiguousarray(u, dtype=np.float64).reshape(nl.n, -1)
    lo, hi = uu.copy(), uu.copy()
    threads_for(nl.nnz)
    _neighbour_range(nl.indptr, nl.indices, uu, lo, hi)
    return lo.reshape(np.shape(u)), hi.reshape(np.shape(u))


@njit(cache=True, parallel=True)
def _neighbour_range(indptr, indices, u, lo, hi):
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            for c in range(u.shape[1]):
                lo[i, c] = min(lo[i, c], u[j, c])
                hi[i, c] = max(hi[i, c], u[j, c])


def interpolate(
    points: np.ndarray,
    query: np.ndarray,
    values: np.ndarray,
    h: float,
    kernel: str | Kernel = "quartic",
) -> np.ndarray:
    """Moving-least-squares interpolation of particle values at query points.

    At each query point q the values are fitted with a quadratic polynomial in
    (x - q)/h weighted by the Wendland taper of the least-squares operators
    over the kernel support; the fitted constant is the interpolated value.
    Exact for quadratic fields; a query with fewer than 6 (2D) / 10 (3D)
    particles in its support gets NaN.

    Parameters
    ----------
    points : (n, d) particle positions; query : (m, d); values : (n,) or (n, k)
    """
    x = np.asarray(points, dtype=np.float64)
    q = np.asarray(query, dtype=np.float64).reshape(-1, x.shape[1])
    vals = np.asarray(values, dtype=np.float64)
    flat = vals.reshape(x.shape[0], -1)
    kappa = get_kernel(kernel).support
    both = find_neighbours(np.concatenate([q, x]), h, support=kappa)
    out = np.full((q.shape[0], flat.shape[1]), np.nan)
    d = x.shape[1]
    for k in range(q.shape[0]):  # query points are few (probe lines): a plain loop is fine
        cols = both.indices[both.indptr[k] : both.indptr[k + 1]]
        cols = cols[cols >= q.shape[0]] - q.shape[0]
        xi = (x[cols] - q[k]) / h
        s = np.linalg.norm(xi, axis=1) / kappa
        w = np.where(s < 1, (1 - s) ** 4 * (1 + 4 * s), 0.0)
        quad = [xi[:, a] * xi[:, b] for a in range(d) for b in range(a, d)]
        P = np.column_stack([np.ones(cols.size), xi, *quad])
        if cols.size < P.shape[1] + 1:
            continue
        M = (P * w[:, None]).T @ P
        try:
            coef = np.linalg.solve(M, (P * w[:, None]).T @ flat[cols])
        except np.linalg.LinAlgError:
            continue
        out[k] = coef[0]
    return out.reshape((q.shape[0], *vals.shape[1:]))
