"""Closed domains: the constant pressure, and wall data compatible with it.

In a domain without a free surface (a cavity, a periodic box) the constant is
in the null space of K = Q + eps S (zero row sums make G 1 = 0), so the
pressure is fixed up to a constant and the right-hand side must be orthogonal
to it.  Each such group of unknowns (a connected component of K with K 1 = 0)
gets:

* wall data made compatible: the incompressibility constraint sums to
  1^T (C u + c_B) = 1^T c_B over the group (1^T C = 0), the net flux of the
  wall velocities through the discrete walls.  It vanishes in the continuum
  for walls that slide along themselves, but not discretely where a moving wall
  meets a fixed one (a lid corner).  The smallest change of the wall
  velocities that removes it is taken (:func:`compatible_boundary_flux`), so
  C u^{n+1} + c_B = 0 holds exactly instead of up to a uniform source;
* one pinned unknown (a penalty on its diagonal, which keeps K symmetric
  positive definite), with the right-hand side's mean over the group removed,
  so a single solve gives the solution whose pinned value is 0; the step then
  shifts the group's pressure to zero mean.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from numba import njit

from ...neighbours import NeighbourList
from .galerkin import BoundaryData, Projection, symmetric_gradient
from .pressure_operator import PressureOperator
from .sparse import row_components

__all__ = ["compatible_boundary_flux", "floating_groups", "pin"]


def floating_groups(K: sp.csr_matrix | PressureOperator, rtol: float = 1e-9) -> list[np.ndarray]:
    """Connected components c of K with K 1_c = 0 (to `rtol` of the diagonal), each
    as its unknowns in ascending order.

    `K` is a matrix with a symmetric pattern or a :class:`PressureOperator` (whose
    graph is read from its factor C, without forming K).  The components come from one
    union-find pass (numba), the row sums from one product K 1.
    """
    n = K.shape[0]
    if n == 0:
        return []
    rowsum = K @ np.ones(n)
    if isinstance(K, PressureOperator):
        labels = K.component_labels()
        # ruled open on an upper bound of the diagonal, the exact one only if some
        # group may be closed (a free surface opens every group it touches)
        maybe = _closed(labels, rowsum, K.diagonal_bound(), rtol)
        closed = _closed(labels, rowsum, K.diagonal(), rtol) if maybe.any() else maybe
    else:
        K = sp.csr_matrix(K)
        labels = row_components(K.indptr, K.indices, n, square=True)
        closed = _closed(labels, rowsum, K.diagonal(), rtol)
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(closed.size + 1))
    return [order[bounds[c] : bounds[c + 1]] for c in np.flatnonzero(closed)]


@njit(cache=True)
def _closed(labels, rowsum, diag, rtol):
    """Closed flag of every component: each of its row sums within rtol |a_ii|."""
    closed = np.ones(labels.max() + 1, dtype=np.bool_)
    for i in range(labels.size):
        if not abs(rowsum[i]) <= rtol * abs(diag[i]):
            closed[labels[i]] = False
    return closed


def pin(K: sp.csr_matrix | PressureOperator, b: np.ndarray, groups: list[np.ndarray]):
    """(K with the first unknown of every group pinned, b with each group's mean removed).

    The pin adds mean(diag K) to the diagonal of each group's first unknown."""
    if not groups:
        return K, b
    b = b.copy()
    for g in groups:
        b[g] -= b[g].mean()
    if isinstance(K, PressureOperator):
        return K.pinned(groups), b
    K = K.copy()
    penalty = np.mean(K.diagonal())
    for i in (g[0] for g in groups):
        row = slice(K.indptr[i], K.indptr[i + 1])
        at = np.flatnonzero(K.indices[row] == i)
        if at.size:
            K.data[row][at[0]] += penalty
        else:  # no stored diagonal: insert one
            K = (K + sp.csr_matrix(([penalty], ([i], [i])), shape=K.shape)).tocsr()
    return K, b


def compatible_boundary_flux(
    proj: Projection,
    nl: NeighbourList,
    F: np.ndarray,
    group: np.ndarray,
    data: BoundaryData,
    on: np.ndarray | None = None,
) -> BoundaryData:
    """The wall data of a closed group made compatible: `data` with its flux
    1_c^T c_B over the group removed (a new value; `data` is not changed).

    The flux is linear in the wall velocities u_B with gradient g_b = -(V G y)_b,
    y = R 1_c (the symmetric gradient at the wall particle); u_B -> u_B -
    (flux / |g|^2) g is the smallest change that makes it zero.  `on` (bool (n,),
    optional) restricts the change to those boundary particles (an outflow: the
    mass that enters leaves there), when some of them are in reach.
    """
    flux = float(data.c_b[group].sum())
    if flux == 0.0:
        return data
    one = np.zeros(proj.space.R.shape[1])
    one[group] = 1.0
    y = proj.space.R @ one
    volume = np.ones(nl.n)
    g = -symmetric_gradient(nl, F, y, volume)
    g[proj.fluid] = 0.0
    if on is not None and (g[on] != 0.0).any():
        g[~on] = 0.0
    norm2 = float((g * g).sum())
    if norm2 == 0.0:
        return data
    c_b = data.c_b - flux / norm2 * proj.boundary_divergence(nl, F, g)
    return dataclasses.replace(data, c_b=c_b)
