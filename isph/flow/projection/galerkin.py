"""The exact (Galerkin) projection built from antisymmetric pair weights.

With the pair weights F of :mod:`isph.flow.projection.weights`, fluid velocities
u_F (the unknowns of the projection), boundary velocities u_B (data: the wall
velocity at t^{n+1}) and the pressure space p_all = R p_I + r of
:mod:`isph.flow.projection.pressure_space`:

    C   = R^T (V D)[:, F]         the divergence tested on the pressure space
    c_B = R^T (V D)[:, B] u_B     its wall-velocity part
    G p = -V_F^-1 C^T p_I + g_r   the symmetric gradient of R p_I + r at the fluid
    Q   = C V_F^-1 C^T            symmetric positive semi-definite

G = -V^-1 D^T V is the adjoint of the difference divergence, so with

    K = (1 - theta) Q + theta S,   0 <= theta <= 1/2,

(S a V-symmetric compact Laplacian, positive semi-definite)

    M = I - V_F^-1 C^T K^-1 C

is V-self-adjoint and K >= (1 - theta) Q puts its spectrum in
[-theta / (1 - theta), 1] within [-1, 1], for any particle positions: the
dt -> 0 step cannot amplify.  theta = 0 is the exact projection (spectrum
{0, 1}).  Why blend: Q, the product D G of two first-derivative stencils, is
nearly blind to particle-scale (checkerboard) pressure modes, so on disordered
particles the exact projection answers the particle-scale divergence error of
a smooth velocity with large pressure corrections and dissipates it
(Taylor-Green, nx 50: L1 error 0.034 with Q + 0.01 S, 0.0073 with theta = 1/2);
S is stiff on those modes and matches Q on smooth ones, so the blend projects
smooth divergence fully and leaves particle noise alone, as an approximate
projection with a compact Laplacian does, but provably without amplifying.
The adjoint-pair construction follows the SISPH discretisation of Muta,
Ramachandran & Negi (2020), J. Comput. Phys. 415:109521, made exact.

Velocity vectors are stored interleaved, component a of fluid particle f at
``d f + a``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from ...config import threads_for
from ...neighbours import NeighbourList
from ...poisson.laplacian import ETA2
from .pressure_operator import PRESSURE_OPERATORS, PressureOperator
from .pressure_space import PressureSpace
from .weights import row_sums

__all__ = [
    "BoundaryData",
    "Projection",
    "build_projection",
    "compact_laplacian",
    "difference_gradient",
    "symmetric_gradient",
]


@dataclass(frozen=True)
class BoundaryData:
    """The data of one step's projection (a value: a kept projection is not changed).

    Attributes
    ----------
    r : ndarray (n,)
        The affine pressure part of every particle (p_all = R p_I + r).
    c_b : ndarray (n_I,)
        c_B = R^T (V D)[:, B] u_B, the wall velocities' part of the divergence.
    g_r : ndarray (n_F, d)
        The gradient of r at the fluid.
    """

    r: np.ndarray
    c_b: np.ndarray
    g_r: np.ndarray


@dataclass
class Projection:
    """The operators of one step's projection (position-dependent only: the step's
    data are a :class:`BoundaryData` value, :meth:`boundary_data`).

    Attributes
    ----------
    fluid : ndarray of int
        Particle indices of the fluid (the velocity unknowns), n_F.
    space : PressureSpace
    C0 : csr_matrix (n, d n_F)
        (V D)[:, F] over every row (fluid and boundary); C = R^T C0 is applied as
        its two factors (:attr:`C` forms it).
    K : PressureOperator (n_I, n_I)
        (1 - theta) Q + theta S, matrix-free or assembled
        (:mod:`~isph.flow.projection.pressure_operator`).
    volume : ndarray (n_F,)
    """

    fluid: np.ndarray
    space: PressureSpace
    C0: sp.csr_matrix
    K: PressureOperator
    volume: np.ndarray

    @property
    def dim(self) -> int:
        return self.C0.shape[1] // self.fluid.size if self.fluid.size else 0

    @property
    def C(self) -> sp.csr_matrix:
        """C = R^T C0 (n_I, d n_F) assembled (formed on first use: the step applies
        its factors)."""
        return self.K.C

    def boundary_divergence(self, nl: NeighbourList, F: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """R^T (V D)[:, B] u_B for boundary velocities u_B (rows of `ub` off the fluid)."""
        f_col = np.full(nl.n, -1, dtype=np.int64)
        f_col[self.fluid] = np.arange(self.fluid.size)
        threads_for(nl.nnz)
        c0 = _boundary_rows(nl.indptr, nl.indices, F, f_col, np.ascontiguousarray(ub, float))
        return self.space.R.T @ c0

    def boundary_data(
        self,
        nl: NeighbourList,
        F: np.ndarray,
        ub: np.ndarray,
        r: np.ndarray,
        data_rows: np.ndarray | None = None,
    ) -> BoundaryData:
        """c_B from the wall velocities `ub` (n, d) and g_r from the affine part `r` (n,).

        On `data_rows` (bool (n,), fluid particles whose own pressure is data: a
        free surface) the gradient of r takes the difference form
        (1/V_i) sum_j (r_j - r_i) F_ij, the symmetric form less 2 r_i sum_j F_ij / V_i:
        a Robin surface value r_i != 0 then exerts no force through the row sum of
        a truncated support, which no zero-sum correction can remove there (the
        support has no partners beyond the surface).  Data do not enter M.
        """
        c_b = self.boundary_divergence(nl, F, ub)
        v2 = np.repeat(self.volume, self.dim)
        g_r = -(self.C0.T @ r / v2).reshape(-1, self.dim)
        if data_rows is not None and data_rows.any():
            on = data_rows[self.fluid]
            i = self.fluid[on]
            g_r[on] -= 2.0 * r[i, None] * row_sums(nl, F)[i] / self.volume[on, None]
        return BoundaryData(r, c_b, g_r)

    def divergence(self, u: np.ndarray, data: BoundaryData | None = None) -> np.ndarray:
        """C u_F (+ c_B of `data`) for fluid velocities u (n_F, d): the tested
        divergence (n_I,)."""
        div = self.space.R.T @ (self.C0 @ u.ravel())
        return div if data is None else div + data.c_b

    def gradient(self, p: np.ndarray, data: BoundaryData | None = None) -> np.ndarray:
        """G p on the fluid (n_F, d) from the unknowns p_I (+ g_r of `data`: the
        gradient of R p_I + r)."""
        g = -(self.C0.T @ (self.space.R @ p)).reshape(-1, self.dim) / self.volume[:, None]
        return g if data is None else g + data.g_r

    def correct(self, u: np.ndarray, dp: np.ndarray, dt: float, rho: float) -> np.ndarray:
        """u - (dt / rho) G dp (linear part: the increment has no affine part)."""
        return u - dt / rho * self.gradient(dp)


def build_projection(
    nl: NeighbourList,
    F: np.ndarray,
    space: PressureSpace,
    fluid: np.ndarray,
    volume: np.ndarray,
    stabilisation: float,
    S: sp.csr_matrix | None,
    operator: str = "matrix_free",
) -> Projection:
    """Assemble C0; K = (1 - theta) Q + theta S as the `operator` of
    :data:`PRESSURE_OPERATORS` names (S: :func:`compact_laplacian`)."""
    d = nl.dim
    f_idx = np.flatnonzero(fluid)
    f_col = np.full(nl.n, -1, dtype=np.int64)
    f_col[f_idx] = np.arange(f_idx.size)
    threads_for(nl.nnz)
    indptr, indices, data = _fluid_rows(nl.indptr, nl.indices, F, f_col)
    C0 = sp.csr_matrix((data, indices, indptr), shape=(nl.n, d * f_idx.size))
    inverse_volume = 1.0 / np.repeat(volume[f_idx], d)
    K = PRESSURE_OPERATORS.get(operator)(C0, space.R, inverse_volume, stabilisation, S)
    return Projection(f_idx, space, C0, K, volume[f_idx])


@njit(cache=True, parallel=True)
def _fluid_rows(indptr, indices, F, f_col):
    """(V D) of every row on the fluid-velocity columns (CSR).

    (V D u)_i = sum_j F_ij . (u_j - u_i): columns d f_col[j] + a for fluid j and,
    on a fluid row, the diagonal -sum_j F_ij.  Rows are independent (both passes
    run on all threads).
    """
    n = indptr.shape[0] - 1
    d = F.shape[1]
    count = np.zeros(n + 1, dtype=np.int64)
    for i in prange(n):
        c = 0
        for p in range(indptr[i], indptr[i + 1]):
            if f_col[indices[p]] >= 0:
                c += d
        count[i + 1] = c
    out_ptr = np.cumsum(count)
    out_idx = np.empty(out_ptr[-1], dtype=np.int32)
    out_val = np.zeros(out_ptr[-1])
    for i in prange(n):
        k = out_ptr[i]
        diag = -1
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if f_col[j] >= 0:
                if j == i:
                    diag = k
                for a in range(d):
                    out_idx[k + a] = d * f_col[j] + a
                    out_val[k + a] = F[p, a]
                k += d
        if diag >= 0:
            for a in range(d):
                s = 0.0
                for p in range(indptr[i], indptr[i + 1]):
                    s += F[p, a]
                out_val[diag + a] = -s
    return out_ptr, out_idx, out_val


@njit(cache=True, parallel=True)
def _boundary_rows(indptr, indices, F, f_col, ub):
    """The boundary-velocity part of (V D u)_i for every row i."""
    n = indptr.shape[0] - 1
    d = F.shape[1]
    c0 = np.zeros(n)
    for i in prange(n):
        own = f_col[i] < 0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            for a in range(d):
                if f_col[j] < 0:
                    c0[i] += F[p, a] * ub[j, a]
                if own:
                    c0[i] -= F[p, a] * ub[i, a]
    return c0


def compact_laplacian(
    nl: NeighbourList, kgf: np.ndarray, volume: np.ndarray, unknown: np.ndarray, fluid: np.ndarray
) -> sp.csr_matrix:
    """S on the unknowns: (S p)_i = sum_j c_ij (p_i - p_j) over fluid neighbours,

    c_ij = -2 V_i V_j (1/(h r)) dW/dR r^2 / (r^2 + 0.01 h^2) >= 0 (Brookshaw 1985),
    p = 0 on free-surface particles (their pairs add to the diagonal), no pairs
    with boundary particles (a Neumann wall).  Symmetric positive semi-definite.
    `kgf` is :func:`isph.operators.kernel_gradient_factor` of `nl`.
    """
    idx = np.flatnonzero(unknown)
    col = np.full(nl.n, -1, dtype=np.int64)
    col[idx] = np.arange(idx.size)
    threads_for(nl.nnz)
    ptr, ind, val = _compact_rows(
        nl.indptr, nl.indices, nl.r, nl.h, kgf, volume, np.asarray(fluid, np.bool_), col, ETA2
    )
    return sp.csr_matrix((val, ind, ptr), shape=(idx.size,) * 2)


@njit(cache=True, parallel=True)
def _compact_rows(indptr, indices, r, h, kgf, vol, fluid, col, eta2):
    """The rows of S (see :func:`compact_laplacian`) in CSR, in the list's column order:
    each row's length counted, then every row filled, both row by row in parallel."""
    n = indptr.shape[0] - 1
    counts = np.zeros(n, dtype=np.int64)
    for i in prange(n):
        if col[i] >= 0:
            m = 0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                m += j == i or (fluid[j] and col[j] >= 0)
            counts[i] = m
    rows = np.flatnonzero(col >= 0)
    ptr = np.zeros(rows.size + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(counts[rows])
    ind = np.empty(ptr[-1], dtype=np.int32)
    val = np.empty(ptr[-1])
    for q in prange(rows.size):
        i = rows[q]
        row = col[i]
        k = ptr[row]
        diag = -1
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and fluid[j]:
                hij = 0.5 * (h[i] + h[j])
                r2 = r[p] * r[p]
                c = -2.0 * vol[i] * vol[j] * kgf[p] * r2 / (r2 + eta2 * hij * hij)
                s += c
                if col[j] >= 0:
                    ind[k] = col[j]
                    val[k] = -c
                    k += 1
            elif j == i:
                diag = k
                ind[k] = row
                k += 1
        if diag >= 0:
            val[diag] = s
    return ptr, ind, val


def symmetric_gradient(nl: NeighbourList, F: np.ndarray, p: np.ndarray, volume: np.ndarray):
    """(G p)_i = (1/V_i) sum_j (p_i + p_j) F_ij of every particle, (n, d)."""
    out = np.zeros((nl.n, nl.dim))
    threads_for(nl.nnz)
    _symmetric_gradient(nl.indptr, nl.indices, F, p, out)
    return out / volume[:, None]


@njit(cache=True, parallel=True)
def _symmetric_gradient(indptr, indices, F, p, out):
    for i in prange(indptr.shape[0] - 1):
        for q in range(indptr[i], indptr[i + 1]):
            s = p[i] + p[indices[q]]
            for a in range(F.shape[1]):
                out[i, a] += s * F[q, a]


def difference_gradient(nl: NeighbourList, F: np.ndarray, u: np.ndarray, volume: np.ndarray):
    """(grad u)_i = (1/V_i) sum_j F_ij (x) (u_j - u_i): (n, d) for a scalar u, (n, d, k)
    for a field with k components (entry [i, a, b] = d u_b / d x_a)."""
    uu = np.ascontiguousarray(u, dtype=np.float64).reshape(nl.n, -1)
    out = np.zeros((nl.n, nl.dim, uu.shape[1]))
    threads_for(nl.nnz)
    _difference_gradient(nl.indptr, nl.indices, F, uu, out)
    out /= volume[:, None, None]
    return out.reshape((nl.n, nl.dim, *np.shape(u)[1:]))


@njit(cache=True, parallel=True)
def _difference_gradient(indptr, indices, F, u, out):
    for i in prange(indptr.shape[0] - 1):
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            for b in range(u.shape[1]):
                du = u[j, b] - u[i, b]
                for a in range(F.shape[1]):
                    out[i, a, b] += F[q, a] * du
