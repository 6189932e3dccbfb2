"""SPH Laplacians assembled straight into scipy CSR from the neighbour CSR.

The matrix reuses the neighbour list's ``indptr`` and ``indices`` (self pair =
diagonal, columns sorted); only ``data`` is computed, in numba.  Every scheme
has zero row sums (a_ii = -sum_{j != i} a_ij), so constants are in the null
space exactly.

Schemes (``LAPLACIANS``)
------------------------
``brookshaw`` (default)
    Brookshaw (1985), *Proc. Astron. Soc. Aust.* 6:207; Cummins & Rudman
    (1999), *J. Comput. Phys.* 152:584:

        (Lap u)_i = sum_j 2 V_j (u_i - u_j) F_ij,
        F_ij = (1/h_ij) dW/dR * r_ij / (r_ij^2 + eta^2),  eta^2 = 0.01 h_ij^2,

    i.e. a_ij = -2 V_j F_ij.  Second order on a lattice with full kernel
    support; inconsistent (no convergence) on disordered particles and where
    the support is truncated.  diag(V) A is symmetric: left null vector V.
``brookshaw_normalised``
    brookshaw divided by its discrete second moment,

        a_ij = -2 V_j F_ij / beta_i,   beta_i = -(1/d) sum_j V_j F_ij r_ij^2,

    so that it is exact for quadratic fields on a symmetric lattice with full
    support.  At a fixed h/dx the plain brookshaw sum carries a relative error
    of a few per cent that does not vanish under refinement (the lattice second
    moment of the kernel and the eta regularisation: beta = 0.967 for the
    quartic at h = 1.3 dx in 2D), so its observed order on a full-support
    lattice is ~0; the normalised form converges at second order there and,
    like brookshaw, fails where the support is truncated or disordered.
    Left null vector V beta.
``variable_density``
    The pressure-equation form for Lap_rho p = div((1/rho) grad p) of
    Cummins & Rudman (1999), eq. (32):

        a_ij = -8 m_j / (rho_i + rho_j)^2 F_ij,   m_j = V_j rho_j,

    which reduces to brookshaw / rho for uniform density.  Left null vector m.
``consistent``
    Kernel-weighted least-squares (GFDM/MLS) second-derivative operator:
    the trace of the Hessian of the weighted quadratic fit of
    :func:`isph.operators.least_squares_weights` (Liszka & Orkisz 1980;
    Benito et al. 2001).  Exact for quadratic fields on any non-degenerate
    neighbourhood, including disordered particles and truncated supports at
    boundaries, hence second-order convergent where brookshaw is not.  Cost:
    one (d + d(d+1)/2)-square Cholesky solve per particle (5x5 in 2D, 9x9 in
    3D), about 2-4x the brookshaw assembly; the matrix is not symmetric and
    not an M-matrix, so use QMR/GMRES/BiCGSTAB (CG is refused).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from ..arguments import as_field
from ..config import threads_for
from ..errors import InputError
from ..kernels import DEFAULT_KERNEL, Kernel, get_kernel, kernel_value
from ..neighbours import NeighbourList, find_neighbours
from ..operators import (
    corrected_gradient_weights,
    least_squares_weights,
    neumann_laplacian_weights,
)
from ..registry import Registry

__all__ = ["DEFAULT_LAPLACIAN", "LAPLACIANS", "LaplacianScheme", "assemble_laplacian", "csr_from"]

DEFAULT_LAPLACIAN = "brookshaw"
ETA2 = 0.01  # eta^2 / h^2: keeps F finite for coincident particles


@dataclass
class NeumannRows:
    """Rows of Neumann particles: ``sum_j data_ij u_j = f_coef f_i + g_coef_i g_i``."""

    data: np.ndarray  # (nnz,), zero outside Neumann rows
    f_coef: float
    g_coef: np.ndarray  # (n,)


@dataclass
class LaplacianOperators:
    """What a scheme builds on a neighbour list.

    Attributes
    ----------
    data : ndarray (nnz,)
        Laplacian entries on the neighbour pattern.
    left_null : ndarray (n,) or None
        y with y^T A = 0 when every row is a Laplacian row; None when there is
        no closed form.
    neumann : NeumannRows or None
        The rows of Neumann particles, when some were asked for.
    gradient : ndarray (nnz, d) or None
        Gradient weights of the scheme's consistency, when asked for (Robin
        rows, the simulator's pressure gradient) or free (the consistent fit).
    degenerate : ndarray (n,) bool or None
        With ``strict=False``: rows whose neighbourhood could not support the
        operators (their weights are zero; the caller must give them another row).
    """

    data: np.ndarray
    left_null: np.ndarray | None
    neumann: NeumannRows | None = None
    gradient: np.ndarray | None = None
    degenerate: np.ndarray | None = None


Build = Callable[
    [
        NeighbourList,
        np.ndarray,
        np.ndarray | None,
        Kernel,
        np.ndarray | None,
        np.ndarray | None,
        bool,
    ],
    LaplacianOperators,
]


@dataclass(frozen=True)
class LaplacianScheme:
    """A Laplacian discretisation.

    ``build(nl, volume, density, kernel, bc=None, with_gradient=False, strict=True)
    -> LaplacianOperators``: `bc` (:class:`~isph.poisson.boundary.BoundaryConditions`,
    or None for plain Laplacian rows everywhere) says which rows are Neumann
    (built here) and Dirichlet (skipped: they need no neighbours); with
    ``strict=False`` degenerate rows are reported, not raised.
    ``gradient(nl, volume, kernel) -> (nnz, d)`` weights of the gradient of the
    same consistency, for derived fields (E = -grad phi, the pressure gradient).
    """

    name: str
    build: Build
    gradient: Callable[[NeighbourList, np.ndarray, Kernel], np.ndarray]
    needs_density: bool = False


LAPLACIANS: Registry[LaplacianScheme] = Registry("laplacian")

BROOKSHAW, NORMALISED, VARIABLE_DENSITY = 0, 1, 2


@njit(cache=True, parallel=True)
def _radial(indptr, indices, r, h, v, rho, mode, dim, bounds, dw, data, beta):
    """Brookshaw-type rows a_ij = -c_ij F_ij / beta_i, a_ii = -sum_j a_ij.

    beta_i = -(1/d) sum_j V_j F_ij r_ij^2 with NORMALISED, else 1.
    """
    for i in prange(indptr.shape[0] - 1):
        diag = 0.0
        moment = 0.0
        self_p = -1
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                self_p = p
                continue
            hij = 0.5 * (h[i] + h[j])
            dwdr = kernel_value(r[p] / hij, bounds, dw) / hij**dim
            F = dwdr / hij * r[p] / (r[p] * r[p] + ETA2 * hij * hij)
            if mode == VARIABLE_DENSITY:
                s = rho[i] + rho[j]
                c = 8.0 * v[j] * rho[j] / (s * s)
            else:
                c = 2.0 * v[j]
            data[p] = -c * F
            diag += c * F
            moment -= v[j] * F * r[p] * r[p]
        data[self_p] = diag
        beta[i] = 1.0
        if mode == NORMALISED and moment > 0.0:
            beta[i] = moment / dim
            for p in range(indptr[i], indptr[i + 1]):
                data[p] /= beta[i]


def _radial_scheme(mode: int) -> Build:
    def build(nl, v, rho, kernel, bc=None, with_gradient=False, strict=True):
        threads_for(nl.n)
        bounds, _, dw = kernel.table(nl.dim)
        data = np.empty(nl.nnz)
        beta = np.empty(nl.n)
        rr = v if rho is None else rho  # read only by VARIABLE_DENSITY
        _radial(nl.indptr, nl.indices, nl.r, nl.h, v, rr, mode, nl.dim, bounds, dw, data, beta)
        # diag(y) A is symmetric with zero row sums, so y^T A = 0
        y = v * rr if mode == VARIABLE_DENSITY else v * beta
        neumann = grad = None
        bad = None if strict else np.zeros(nl.n, dtype=bool)
        has_neumann = bc is not None and bool(bc.neumann.any())
        if has_neumann or with_gradient:
            grad = corrected_gradient_weights(nl, v, kernel, rows=_needed(bc), degenerate=bad)
        if has_neumann:
            # n_i . grad u_i = g_i with the Bonet-Lok corrected SPH gradient
            rows = np.repeat(bc.normals, np.diff(nl.indptr), axis=0)
            neumann = NeumannRows(np.einsum("pa,pa->p", grad, rows), 0.0, np.ones(nl.n))
        return LaplacianOperators(data, y, neumann, grad, bad)

    return build


def _needed(bc) -> np.ndarray | None:
    """Rows whose operators are used: all but Dirichlet rows (which need no neighbours)."""
    return None if bc is None else ~bc.dirichlet


def _consistent(nl, v, rho, kernel, bc=None, with_gradient=False, strict=True):
    bad = None if strict else np.zeros(nl.n, dtype=bool)
    w = least_squares_weights(nl, v, kernel, rows=_needed(bc), degenerate=bad)
    neumann = None
    if bc is not None and bc.neumann.any():
        wn, g_coef = neumann_laplacian_weights(
            nl, v, kernel, bc.normals, bc.neumann & ~(bad if bad is not None else False), bad
        )
        neumann = NeumannRows(wn, 1.0, g_coef)
    grad = np.ascontiguousarray(w[:, : nl.dim])  # free: the same fit
    return LaplacianOperators(np.ascontiguousarray(w[:, nl.dim]), None, neumann, grad, bad)


def _quadratic_gradient(nl: NeighbourList, v, kernel: Kernel) -> np.ndarray:
    return np.ascontiguousarray(least_squares_weights(nl, v, kernel)[:, : nl.dim])


LAPLACIANS.add(
    "brookshaw",
    LaplacianScheme("brookshaw", _radial_scheme(BROOKSHAW), corrected_gradient_weights),
)
LAPLACIANS.add(
    "brookshaw_normalised",
    LaplacianScheme("brookshaw_normalised", _radial_scheme(NORMALISED), corrected_gradient_weights),
)
LAPLACIANS.add(
    "variable_density",
    LaplacianScheme(
        "variable_density",
        _radial_scheme(VARIABLE_DENSITY),
        corrected_gradient_weights,
        needs_density=True,
    ),
)
LAPLACIANS.add("consistent", LaplacianScheme("consistent", _consistent, _quadratic_gradient))


def csr_from(nl: NeighbourList, data: np.ndarray) -> sp.csr_matrix:
    """A CSR matrix with the neighbour pattern (sorted columns, diagonal stored) and `data`."""
    A = sp.csr_matrix((data, nl.indices, nl.indptr), shape=(nl.n, nl.n))
    A.has_sorted_indices = True
    return A


def assemble_laplacian(
    neighbours: NeighbourList | np.ndarray,
    volume: float | np.ndarray,
    *,
    h: float | np.ndarray | None = None,
    kernel: str | Kernel = DEFAULT_KERNEL,
    laplacian: str = DEFAULT_LAPLACIAN,
    density: float | np.ndarray | None = None,
    periodic: Sequence[bool] | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
) -> sp.csr_matrix:
    """Assemble the SPH Laplacian as an (n, n) CSR matrix with sorted columns.

    Parameters
    ----------
    neighbours : NeighbourList or array_like (n, d)
        A neighbour list, or particle positions (then `h` is required and the
        neighbours are searched with the kernel's support).
    volume : float or array_like (n,)
        Particle volumes V = m / rho.
    h : float or array_like (n,), optional
        Smoothing length(s); only with positions.
    kernel : str
        A name in :data:`isph.kernels.KERNELS`.
    laplacian : str
        A name in :data:`LAPLACIANS` (see the module docstring for formulas).
    density : float or array_like (n,), optional
        Required by ``variable_density``.
    periodic, box
        Passed to :func:`isph.neighbours.find_neighbours` with positions.

    Returns
    -------
    scipy.sparse.csr_matrix
        A with (Lap u)_i = sum_j A_ij u_j.
    """
    scheme = LAPLACIANS.get(laplacian)
    k = get_kernel(kernel)
    if isinstance(neighbours, NeighbourList):
        nl = neighbours
    else:
        if h is None:
            raise InputError("h is required when assemble_laplacian is given positions")
        nl = find_neighbours(neighbours, h, support=k.support, periodic=periodic, box=box)
    v = as_field(volume, nl.n, "volume", positive=True)
    rho = None
    if scheme.needs_density:
        if density is None:
            raise InputError(f"laplacian {scheme.name!r} needs density")
        rho = as_field(density, nl.n, "density", positive=True)
    return csr_from(nl, scheme.build(nl, v, rho, k).data)
