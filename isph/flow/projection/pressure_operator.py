"""The pressure operator K = (1 - theta) C V_F^-1 C^T + theta S of one step.

Two ways to apply it, registered in :data:`PRESSURE_OPERATORS` by the name a scene
gives as ``projection.operator``:

* ``"matrix_free"`` (default): K x = (1 - theta) C (V_F^-1 (C^T x)) + theta S x from
  the factors C (n_I x d n_F) and S, one fused numba pass over each per product.
  C C^T has two-hop reach (about 70 entries a row in 2D, 800 in 3D, against C's 45
  and S's 20 / 80), so forming it costs more than the solve that uses it.  Named
  preconditioners are built from S, the compact Laplacian, which matches Q on smooth
  pressures: one V-cycle of AMG(S) costs 1/2.5 (2D) to 1/18 (3D) of one of AMG(K)
  for about the same iterations (``../docs/benchmarks.md``);
* ``"assembled"``: K formed by :func:`~isph.flow.projection.sparse.gram_product` and
  preconditioned by itself (the reference, and what the tests' dense checks use).

Both are symmetric by construction (QMR takes its one-product form without a test).
A closed domain's constant is pinned by :meth:`PressureOperator.pinned`: the first
unknown of every closed group gets mean(diag K) on its diagonal, as
:func:`~isph.flow.projection.gauge.pin` does for a matrix.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from ...config import balanced_cuts, threads_for
from ...poisson.operator import CSROperator, Operator
from ...registry import Registry
from .sparse import (
    gram_product,
    row_components,
    scatter_row,
    transpose,
    two_level_components,
    weighted_product,
)

__all__ = ["PRESSURE_OPERATORS", "AssembledPressure", "PressureOperator"]

#: how a step applies K: name -> builder(C0, R, inverse_volume, theta, S) -> PressureOperator
PRESSURE_OPERATORS: Registry[Callable[..., PressureOperator]] = Registry(
    "pressure operator", argument="projection.operator"
)


class PressureOperator(Operator):
    """K = (1 - theta) C diag(w) C^T + theta S + diag(pin), applied matrix-free.

    C = R^T C0 is never formed: K x = R^T C0 (w * (C0^T (R x))) + theta S x, where
    C0 is the tested divergence of every row and R the pressure space's map from the
    unknowns to every particle (identity rows for the unknowns, the wall rows' fits).
    In 3D C has about twice C0's entries (7,840 fitted wall rows of ~78 unknowns each
    at the dam break's nx 100), so the factored product reads fewer numbers than C's,
    and the product R^T C0 is not paid for each step.

    Parameters
    ----------
    C0 : csr_matrix (n, d n_F)
        (V D)[:, F] over every row.
    R : csr_matrix (n, n_I)
        The pressure space's map p_all = R p_I + r.
    inverse_volume : ndarray (d n_F,)
        V_F^-1, repeated per velocity component.
    theta : float
        The blend of K.
    S : csr_matrix (n_I, n_I) or None
        The compact Laplacian (needed when theta > 0; the preconditioners' source).
    """

    symmetric = True

    def __init__(
        self,
        C0: sp.csr_matrix,
        R: sp.csr_matrix,
        inverse_volume: np.ndarray,
        theta: float,
        S: sp.csr_matrix | None,
    ) -> None:
        n = R.shape[1]
        self.C0, self.R, self.S = C0, R, S
        self.theta = float(theta) if S is not None else 0.0
        self.RT = transpose(R)
        self.inverse_volume = inverse_volume
        self.shape = (n, n)
        self.pin = np.zeros(n)  # the gauge's penalty on the diagonal
        self._w = (1.0 - self.theta) * inverse_volume
        self._threads = threads_for(C0.nnz)
        self._y = np.empty((self._threads, C0.shape[1]))  # C0^T z, a share per thread
        self._z = np.empty((2, C0.shape[0]))  # R x and C0 y
        self._part = np.empty(self._threads)
        self._diag: np.ndarray | None = None
        self._C: sp.csr_matrix | None = None
        self._s = _csr_arrays(S) if S is not None else _csr_arrays(sp.csr_matrix((n, n)))
        # the blocks cut at equal work (rows of walls out of the fluid's reach have none)
        self._cuts = (balanced_cuts(C0.indptr + R.indptr, self._threads),
                      balanced_cuts(self.RT.indptr + self._s[0], self._threads))  # fmt: skip
        self._assemble()

    def _assemble(self) -> None:
        """What a subclass forms once its factors are set (nothing: matrix-free)."""

    @property
    def C(self) -> sp.csr_matrix:
        """C = R^T C0 (n_I, d n_F), formed on first use (the assembled forms, tests)."""
        if self._C is None:
            self._C = weighted_product(self.RT, self.C0)
        return self._C

    # --- the products ----------------------------------------------------------------
    def matvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        self.matvec_dot(x, out)
        return out

    def matvec_dot(self, x: np.ndarray, out: np.ndarray) -> float:
        threads_for(self.C0.nnz)
        return _apply(*_csr_arrays(self.C0), *_csr_arrays(self.R), *_csr_arrays(self.RT),
                      self._w, *self._s, self.theta, self.pin, x, self._z, self._y,
                      self._part, *self._cuts, out)  # fmt: skip

    def diagonal(self) -> np.ndarray:
        if self._diag is None:
            chunks = threads_for(self.R.nnz * max(1, self.C0.nnz // max(1, self.C0.shape[0])))
            self._diag = _diagonal(*_csr_arrays(self.C0), *_csr_arrays(self.RT), self._w,
                                   *self._s, self.theta, chunks)  # fmt: skip
        return self._diag + self.pin

    def diagonal_signs(self) -> np.ndarray:
        """+1 everywhere without the diagonal when theta S_ii > 0 on every unknown
        (diag K >= theta S_ii + pin, C diag(w) C^T being positive semi-definite)."""
        if self.theta > 0 and self.S is not None and np.all(self.S.diagonal() > 0):
            return np.ones(self.shape[0])
        return super().diagonal_signs()

    def diagonal_bound(self) -> np.ndarray:
        """An upper bound of diag K at the cost of one pass over C0 and R: by the
        triangle inequality in the w-norm, (C diag(w) C^T)_ii = ||sum_k R_ki C0_k||_w^2
        <= (sum_k |R_ki| ||C0_k||_w)^2, exact on a row of C that is one row of C0 (every
        fluid unknown).  What the closed-group test needs to rule a group open without
        the exact diagonal (a tenth of a 3D step)."""
        threads_for(self.C0.nnz)
        return _diagonal_bound(*_csr_arrays(self.C0), *_csr_arrays(self.RT), self._w,
                               *self._s, self.theta) + self.pin  # fmt: skip

    # --- assembled forms ------------------------------------------------------------
    def tocsr(self) -> sp.csr_array:
        """K assembled with :func:`gram_product` (the pin added)."""
        if self.S is not None and self.theta:
            K = gram_product(self.C, self.inverse_volume, 1.0 - self.theta, self.S, self.theta)
        else:
            K = gram_product(self.C, self.inverse_volume)
        return sp.csr_array(_with_diagonal(K, self.pin))

    def toarray(self) -> np.ndarray:
        return self.tocsr().toarray()

    def approximation(self) -> sp.csr_array:
        """S with the pin on its diagonal (K assembled when there is no S)."""
        if self.S is None:
            return self.tocsr()
        return sp.csr_array(_with_diagonal(self.S, self.pin))

    # --- the gauge --------------------------------------------------------------------
    def pinned(self, groups: Sequence[np.ndarray]) -> PressureOperator:
        """The same K with the first unknown of every group pinned (mean(diag K) added)."""
        out = self._copy()
        if groups:
            penalty = float(np.mean(self.diagonal()))
            for g in groups:
                out.pin[g[0]] += penalty
        return out

    def component_labels(self) -> np.ndarray:
        """The connected component of every unknown in K's graph, (n,) labels 0, 1, ...

        K couples i and k when rows i and k of C = R^T C0 share a column: unknown i
        reaches every particle row that R maps it to, and that row every column of
        its row of C0.  One union-find pass over R's and C0's entries (no product).
        """
        return two_level_components(self.R, self.C0)

    def _copy(self) -> PressureOperator:
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.pin = self.pin.copy()
        for work in ("_y", "_z", "_part"):
            setattr(out, work, np.empty_like(getattr(self, work)))
        return out


class AssembledPressure(PressureOperator):
    """K formed once (:func:`gram_product`) and applied as a CSR matrix; preconditioners
    are built from K itself."""

    def _assemble(self) -> None:
        self.K = super().tocsr()
        self._csr = CSROperator(self.K, symmetric=True)

    def matvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        return self._csr.matvec_into(x, out)

    def matvec_dot(self, x: np.ndarray, out: np.ndarray) -> float:
        return self._csr.matvec_dot(x, out)

    def diagonal(self) -> np.ndarray:
        return self.K.diagonal()

    def tocsr(self) -> sp.csr_array:
        return self.K

    def approximation(self) -> sp.csr_array:
        return self.K

    def component_labels(self) -> np.ndarray:
        return row_components(self.K.indptr, self.K.indices, self.K.shape[1], square=True)

    def pinned(self, groups: Sequence[np.ndarray]) -> AssembledPressure:
        out = self._copy()
        if groups:
            penalty = float(np.mean(self.K.diagonal()))
            for g in groups:
                out.pin[g[0]] += penalty
            out.K = sp.csr_array(_with_diagonal(self.K, out.pin - self.pin))
            out._csr = CSROperator(out.K, symmetric=True)
        return out


PRESSURE_OPERATORS.add("matrix_free", PressureOperator)
PRESSURE_OPERATORS.add("assembled", AssembledPressure)


def _csr_arrays(A: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return A.indptr, A.indices, A.data


def _with_diagonal(A: sp.csr_matrix, d: np.ndarray) -> sp.csr_matrix:
    """A + diag(d) (a copy; A itself when d is zero)."""
    if not d.any():
        return A
    return sp.csr_matrix(A + sp.diags_array(d, format="csr"))


@njit(cache=True, parallel=True)
def _apply(c_ptr, c_idx, c_val, r_ptr, r_idx, r_val, q_ptr, q_idx, q_val, w,
           s_ptr, s_idx, s_val, theta, pin, x, zt, ys, part, cut_all, cut_i, out):  # fmt: skip
    """out = R^T C0 (w * (C0^T (R x))) + theta S x + pin * x; returns x . out.

    (q: R^T in CSR.)  The rows are cut into ``ys.shape[0]`` blocks of about equal
    work, one a thread (`cut_all` over every particle, `cut_i` over the unknowns):
    z = R x row by row; each block scatters its rows' share of C0^T z into its own
    row of `ys` (no transpose of C0 is stored), the shares are summed; t = C0 y row
    by row (where R maps to the row), and each block of unknowns gathers R^T t,
    S x and its part of the dot product (`part`).  The blocks and the order of every
    sum are fixed, so the result does not depend on the threads' timing.  Indices are
    cast to unsigned: numba then drops its negative-index test.
    """
    chunks, m = ys.shape
    z = zt[0]
    t = zt[1]
    for c in prange(chunks):
        for k in range(cut_all[c], cut_all[c + 1]):
            v = 0.0
            for p in range(np.uint64(r_ptr[k]), np.uint64(r_ptr[k + 1])):
                v += r_val[p] * x[np.uint64(r_idx[p])]
            z[k] = v
    for c in prange(chunks):
        y = ys[c]
        for j in range(m):
            y[j] = 0.0
        for k in range(cut_all[c], cut_all[c + 1]):
            zk = z[k]
            if zk != 0.0:
                for p in range(np.uint64(c_ptr[k]), np.uint64(c_ptr[k + 1])):
                    y[np.uint64(c_idx[p])] += c_val[p] * zk
    y = ys[0]
    cut = (m + chunks - 1) // chunks
    for c in prange(chunks):
        for j in range(c * cut, min(m, (c + 1) * cut)):
            v = y[j]
            for b in range(1, chunks):
                v += ys[b, j]
            y[j] = v * w[j]
    for c in prange(chunks):
        for k in range(cut_all[c], cut_all[c + 1]):
            v = 0.0
            if r_ptr[k + 1] > r_ptr[k]:
                for p in range(np.uint64(c_ptr[k]), np.uint64(c_ptr[k + 1])):
                    v += c_val[p] * y[np.uint64(c_idx[p])]
            t[k] = v
    for c in prange(chunks):
        acc = 0.0
        for i in range(cut_i[c], cut_i[c + 1]):
            s = 0.0
            for p in range(np.uint64(q_ptr[i]), np.uint64(q_ptr[i + 1])):
                s += q_val[p] * t[np.uint64(q_idx[p])]
            if theta != 0.0:
                u = 0.0
                for p in range(np.uint64(s_ptr[i]), np.uint64(s_ptr[i + 1])):
                    u += s_val[p] * x[np.uint64(s_idx[p])]
                s += theta * u
            v = s + pin[i] * x[i]
            out[i] = v
            acc += x[i] * v
        part[c] = acc
    total = 0.0
    for c in range(chunks):
        total += part[c]
    return total


@njit(cache=True, parallel=True)
def _diagonal(c_ptr, c_idx, c_val, q_ptr, q_idx, q_val, w, s_ptr, s_idx, s_val, theta, chunks):
    """diag(C diag(w) C^T + theta S) with C = R^T C0 (q: R^T in CSR): row i of C
    accumulated in a dense row (a marker per thread) and its weighted square summed;
    a row of C that is one row of C0 is summed directly."""
    n = q_ptr.size - 1
    m = w.size
    d = np.zeros(n)
    for ch in prange(chunks):
        acc = np.zeros(m)
        mark = np.full(m, -1, dtype=np.int64)
        cols = np.empty(m, dtype=np.int64)
        for i in range(ch, n, chunks):
            q = 0.0
            if q_ptr[i + 1] - q_ptr[i] == 1:
                k = q_idx[q_ptr[i]]
                a = q_val[q_ptr[i]]
                for p in range(c_ptr[k], c_ptr[k + 1]):
                    q += (a * c_val[p]) ** 2 * w[c_idx[p]]
            else:
                nc = 0
                for e in range(q_ptr[i], q_ptr[i + 1]):
                    nc = scatter_row(i, q_idx[e], q_val[e], c_ptr, c_idx, c_val, c_ptr, False,
                                     mark, cols, acc, nc)  # fmt: skip
                for t in range(nc):
                    j = cols[t]
                    q += acc[j] * acc[j] * w[j]
            d[i] = q + _stabilisation_diagonal(s_ptr, s_idx, s_val, theta, i)
    return d


@njit(cache=True, parallel=True)
def _diagonal_bound(c_ptr, c_idx, c_val, q_ptr, q_idx, q_val, w, s_ptr, s_idx, s_val, theta):
    """(sum_k |R_ki| ||C0_k||_w)^2 + theta S_ii of every unknown i (q: R^T in CSR)."""
    m = c_ptr.size - 1
    norm = np.zeros(m)
    for k in prange(m):
        t = 0.0
        for p in range(c_ptr[k], c_ptr[k + 1]):
            t += c_val[p] * c_val[p] * w[c_idx[p]]
        norm[k] = np.sqrt(t)
    n = q_ptr.size - 1
    out = np.zeros(n)
    for i in prange(n):
        b = 0.0
        for e in range(q_ptr[i], q_ptr[i + 1]):
            b += abs(q_val[e]) * norm[q_idx[e]]
        out[i] = b * b + _stabilisation_diagonal(s_ptr, s_idx, s_val, theta, i)
    return out


@njit(cache=True, inline="always")
def _stabilisation_diagonal(s_ptr, s_idx, s_val, theta, i):
    """theta S_ii (0 when theta is 0)."""
    if theta == 0.0:
        return 0.0
    for p in range(s_ptr[i], s_ptr[i + 1]):
        if s_idx[p] == i:
            return theta * s_val[p]
    return 0.0
