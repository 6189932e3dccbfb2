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

from ...config import threads_for
from ...poisson.operator import CSROperator, Operator
from ...registry import Registry
from .sparse import gram_product, row_components

__all__ = ["PRESSURE_OPERATORS", "AssembledPressure", "PressureOperator"]

#: how a step applies K: name -> builder(C, inverse_volume, theta, S) -> PressureOperator
PRESSURE_OPERATORS: Registry[Callable[..., PressureOperator]] = Registry(
    "pressure operator", argument="projection.operator"
)


class PressureOperator(Operator):
    """K = (1 - theta) C diag(w) C^T + theta S + diag(pin), applied matrix-free.

    Parameters
    ----------
    C : csr_matrix (n_I, d n_F)
        The tested divergence on the unknowns.
    inverse_volume : ndarray (d n_F,)
        V_F^-1, repeated per velocity component.
    theta : float
        The blend of K.
    S : csr_matrix (n_I, n_I) or None
        The compact Laplacian (needed when theta > 0; the preconditioners' source).
    """

    symmetric = True

    def __init__(
        self, C: sp.csr_matrix, inverse_volume: np.ndarray, theta: float, S: sp.csr_matrix | None
    ) -> None:
        n = C.shape[0]
        self.C, self.S, self.theta = C, S, float(theta) if S is not None else 0.0
        self.inverse_volume = inverse_volume
        self.shape = (n, n)
        self.pin = np.zeros(n)  # the gauge's penalty on the diagonal
        self._w = (1.0 - self.theta) * inverse_volume
        self._threads = threads_for(C.nnz)
        self._y = np.empty((self._threads, C.shape[1]))  # C^T x, a share per thread
        self._part = np.empty(self._threads)
        self._diag: np.ndarray | None = None
        self._s = _csr_arrays(S) if S is not None else _csr_arrays(sp.csr_matrix((n, n)))

    # --- the products ----------------------------------------------------------------
    def matvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        self.matvec_dot(x, out)
        return out

    def matvec_dot(self, x: np.ndarray, out: np.ndarray) -> float:
        C = self.C
        threads_for(C.nnz)
        return _apply(C.indptr, C.indices, C.data, self._w, *self._s, self.theta, self.pin,
                      x, self._y, self._part, out)  # fmt: skip

    def diagonal(self) -> np.ndarray:
        if self._diag is None:
            C = self.C
            self._diag = _diagonal(C.indptr, C.indices, C.data, self._w, *self._s, self.theta)
        return self._diag + self.pin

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

        K couples i and k when rows i and k of C share a column: one union-find pass
        over C's entries (no product is formed).
        """
        C = self.C
        return row_components(C.indptr, C.indices, C.shape[1])

    def _copy(self) -> PressureOperator:
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        out.pin = self.pin.copy()
        out._y = np.empty_like(self._y)
        out._part = np.empty_like(self._part)
        return out


class AssembledPressure(PressureOperator):
    """K formed once (:func:`gram_product`) and applied as a CSR matrix; preconditioners
    are built from K itself."""

    def __init__(
        self, C: sp.csr_matrix, inverse_volume: np.ndarray, theta: float, S: sp.csr_matrix | None
    ) -> None:
        super().__init__(C, inverse_volume, theta, S)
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
def _apply(c_ptr, c_idx, c_val, w, s_ptr, s_idx, s_val, theta, pin, x, ys, part, out):
    """out = C (w * (C^T x)) + theta S x + pin * x; returns x . out.

    The rows are cut into ``ys.shape[0]`` blocks, one a thread: each block scatters
    its rows' share of C^T x into its own row of `ys` (no transpose is stored), the
    shares are summed, and each block gathers its rows of C y and S x and its part
    of the dot product (`part`).  The blocks and the order of every sum are fixed,
    so the result does not depend on the threads' timing.  Indices are cast to
    unsigned: numba then drops its negative-index test.
    """
    n = c_ptr.size - 1
    chunks, m = ys.shape
    block = (n + chunks - 1) // chunks
    for c in prange(chunks):
        y = ys[c]
        for j in range(m):
            y[j] = 0.0
        for i in range(c * block, min(n, (c + 1) * block)):
            xi = x[i]
            if xi != 0.0:
                for k in range(np.uint64(c_ptr[i]), np.uint64(c_ptr[i + 1])):
                    y[np.uint64(c_idx[k])] += c_val[k] * xi
    y = ys[0]
    cut = (m + chunks - 1) // chunks
    for c in prange(chunks):
        for j in range(c * cut, min(m, (c + 1) * cut)):
            v = y[j]
            for b in range(1, chunks):
                v += ys[b, j]
            y[j] = v * w[j]
    for c in prange(chunks):
        acc = 0.0
        for i in range(c * block, min(n, (c + 1) * block)):
            s = 0.0
            for k in range(np.uint64(c_ptr[i]), np.uint64(c_ptr[i + 1])):
                s += c_val[k] * y[np.uint64(c_idx[k])]
            if theta != 0.0:
                t = 0.0
                for k in range(np.uint64(s_ptr[i]), np.uint64(s_ptr[i + 1])):
                    t += s_val[k] * x[np.uint64(s_idx[k])]
                s += theta * t
            v = s + pin[i] * x[i]
            out[i] = v
            acc += x[i] * v
        part[c] = acc
    total = 0.0
    for c in range(chunks):
        total += part[c]
    return total


@njit(cache=True)
def _diagonal(c_ptr, c_idx, c_val, w, s_ptr, s_idx, s_val, theta):
    """diag(C diag(w) C^T + theta S)."""
    n = c_ptr.size - 1
    d = np.zeros(n)
    for i in range(n):
        q = 0.0
        for k in range(c_ptr[i], c_ptr[i + 1]):
            q += c_val[k] * c_val[k] * w[c_idx[k]]
        if theta != 0.0:
            for k in range(s_ptr[i], s_ptr[i + 1]):
                if s_idx[k] == i:
                    q += theta * s_val[k]
        d[i] = q
    return d
