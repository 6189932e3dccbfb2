"""Linear operators the Krylov methods apply without a stored matrix.

isph's Krylov methods (:mod:`isph.poisson.solvers`) take either a sparse matrix or
an :class:`Operator`: an object that writes ``A x`` into a preallocated vector.  A
matrix-free operator (the projection's K = C V^-1 C^T + theta S,
:mod:`isph.flow.projection.pressure_operator`) costs one pass over its factors per
product and none of the assembly of their two-hop product.

An operator says what the solver needs to know about it:

* ``symmetric``: A = A^T by construction (no test is run): QMR then takes its
  sign-symmetric form (one product per iteration, as CG) and A^T is A;
* :meth:`Operator.diagonal`: for the sign test and Jacobi;
* :meth:`Operator.approximation`: a sparse matrix close to A that named
  preconditioners are built from (by default A assembled; the projection gives its
  compact Laplacian, whose AMG costs a fraction of the AMG of K);
* :meth:`Operator.tocsr`: A assembled, for the links of a fallback chain that need
  the matrix (ILU, a direct solve), backends without operators and tests (PETSc
  applies an operator as a shell matrix).

References
----------
.. [1] R. Barrett et al., *Templates for the Solution of Linear Systems*, SIAM (1994):
   every method there touches A only through products A x (and A^T x).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import scipy.sparse as sp
from numba import njit

__all__ = ["CSROperator", "Operator"]


class Operator(ABC):
    """A square linear operator applied in place: ``matvec_into(x, out)`` writes A x.

    Subclasses implement :meth:`matvec_into`, :meth:`diagonal` and :meth:`tocsr`;
    :meth:`matvec_dot` (the product with x . A x fused) and :meth:`rmatvec_into`
    (A^T x) have generic forms.

    Attributes
    ----------
    shape : tuple of int
        (n, n).
    symmetric : bool
        True when A = A^T by construction.
    """

    shape: tuple[int, int]
    symmetric: bool = False
    dtype = np.dtype(np.float64)

    @abstractmethod
    def matvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = A x (`out` does not alias `x`); returns out."""

    @abstractmethod
    def diagonal(self) -> np.ndarray:
        """The diagonal of A, (n,)."""

    @abstractmethod
    def tocsr(self) -> sp.csr_array:
        """A assembled (canonical CSR)."""

    def diagonal_signs(self) -> np.ndarray:
        """sign(diag A), (n,): what the solvers' sign test reads (an operator that
        knows its signs without forming its diagonal says so here)."""
        return np.sign(self.diagonal())

    def approximation(self) -> sp.csr_array:
        """The matrix named preconditioners are built from (A assembled by default)."""
        return self.tocsr()

    def matvec_dot(self, x: np.ndarray, out: np.ndarray) -> float:
        """out = A x; returns x . out."""
        return float(np.dot(x, self.matvec_into(x, out)))

    def rmatvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = A^T x (A itself when symmetric; otherwise from the assembled A)."""
        if self.symmetric:
            return self.matvec_into(x, out)
        out[:] = self.tocsr().T @ x
        return out

    def __call__(self, x: np.ndarray, out: np.ndarray, beta: float = 0.0) -> np.ndarray:
        """out = A x + beta out (the Krylov recurrences' form)."""
        if beta == 0.0:
            return self.matvec_into(x, out)
        ax = self.matvec_into(x, np.empty_like(out))
        _axpy_scaled(ax, beta, out)
        return out

    def transposed(self) -> Operator:
        """A^T as an operator (A itself when symmetric)."""
        return self if self.symmetric else CSROperator(self.tocsr().T.tocsr())

    def signed_dot(self, x: np.ndarray, out: np.ndarray, signs: np.ndarray) -> float:
        """out = A x; returns sum_i s_i x_i out_i (`signs`: int8)."""
        if signs.min() == 1:
            return self.matvec_dot(x, out)
        self.matvec_into(x, out)
        return float(np.dot(signs * x, out))

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        return self.matvec_into(x, np.empty(self.shape[0]))


class CSROperator(Operator):
    """A CSR matrix as an :class:`Operator` (numba products, no temporaries)."""

    def __init__(self, A: sp.csr_array | sp.csr_matrix, symmetric: bool = False) -> None:
        self.A = A
        self.indptr, self.indices, self.data = A.indptr, A.indices, A.data
        self.shape = (int(A.shape[0]), int(A.shape[1]))
        self.symmetric = symmetric

    def matvec_into(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        return _csr_matvec(self.indptr, self.indices, self.data, x, out, 0.0)

    def __call__(self, x: np.ndarray, out: np.ndarray, beta: float = 0.0) -> np.ndarray:
        return _csr_matvec(self.indptr, self.indices, self.data, x, out, beta)

    def matvec_dot(self, x: np.ndarray, out: np.ndarray) -> float:
        return _csr_matvec_signed_dot(self.indptr, self.indices, self.data, x, out,
                                      np.ones(x.size, dtype=np.int8))  # fmt: skip

    def signed_dot(self, x: np.ndarray, out: np.ndarray, signs: np.ndarray) -> float:
        return _csr_matvec_signed_dot(self.indptr, self.indices, self.data, x, out, signs)

    def diagonal(self) -> np.ndarray:
        return self.A.diagonal()

    def tocsr(self) -> sp.csr_array:
        return sp.csr_array(self.A)


@njit(cache=True)
def _axpy_scaled(ax, beta, out):  # pragma: no cover - numba
    """out = ax + beta out."""
    for i in range(out.size):
        out[i] = ax[i] + beta * out[i]


@njit(cache=True)
def _csr_matvec(indptr, indices, data, x, out, beta):  # pragma: no cover - numba
    """out = A x + beta * out (out is not read when beta == 0).

    Indices are cast to unsigned so that numba drops its negative-index
    wrap-around test: 1.5x faster, on par with scipy's C++ ``csr_matvec``.
    """
    for i in range(indptr.size - 1):
        s = 0.0
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s += data[k] * x[np.uint64(indices[k])]
        out[i] = s + beta * out[i] if beta != 0.0 else s
    return out


@njit(cache=True)
def _csr_matvec_signed_dot(indptr, indices, data, x, out, s):  # pragma: no cover - numba
    """out = A x; returns sum_i s_i x_i out_i (the dot fused into the product)."""
    acc = 0.0
    for i in range(indptr.size - 1):
        t = 0.0
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            t += data[k] * x[np.uint64(indices[k])]
        out[i] = t
        acc += s[i] * (x[i] * t)
    return acc
