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

import numpy as np
import scipy.sparse as sp
from numba import njit

from ...neighbours import NeighbourList
from .galerkin import Projection, symmetric_gradient

__all__ = ["compatible_boundary_flux", "floating_groups", "pin"]


def floating_groups(K: sp.csr_matrix, rtol: float = 1e-9) -> list[np.ndarray]:
    """Connected components c of K with K 1_c = 0 (to `rtol` of the diagonal), each
    as its unknowns in ascending order.

    K's pattern is symmetric, so its rows are its graph's adjacency lists: one
    breadth-first pass labels the components and checks the row sums (numba;
    ``scipy.sparse.csgraph.connected_components`` and two reductions of K cost
    three times as much in the step).
    """
    if K.shape[0] == 0:
        return []
    K = sp.csr_matrix(K)
    labels, closed = _closed_components(K.indptr, K.indices, K.data, rtol)
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(closed.size + 1))
    return [order[bounds[c] : bounds[c + 1]] for c in np.flatnonzero(closed)]


@njit(cache=True)
def _closed_components(indptr, indices, data, rtol):
    """(component label of every row, closed flag of every component) of a CSR
    matrix with a symmetric pattern; closed: every row sum within rtol |a_ii|."""
    n = indptr.shape[0] - 1
    labels = np.full(n, -1, dtype=np.int64)
    closed = np.ones(n, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    ncomp = 0
    for start in range(n):
        if labels[start] >= 0:
            continue
        labels[start] = ncomp
        head, tail = 0, 1
        queue[0] = start
        while head < tail:
            i = queue[head]
            head += 1
            total, diag = 0.0, 0.0
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                total += data[p]
                if j == i:
                    diag = data[p]
                elif labels[j] < 0:
                    labels[j] = ncomp
                    queue[tail] = j
                    tail += 1
            if not abs(total) <= rtol * abs(diag):
                closed[ncomp] = False
        ncomp += 1
    return labels, closed[:ncomp]


def pin(K: sp.csr_matrix, b: np.ndarray, groups: list[np.ndarray]):
    """(K with the first unknown of every group pinned, b with each group's mean removed)."""
    if not groups:
        return K, b
    K = K.copy()
    b = b.copy()
    penalty = np.mean(K.diagonal())
    for i in (g[0] for g in groups):
        row = slice(K.indptr[i], K.indptr[i + 1])
        at = np.flatnonzero(K.indices[row] == i)
        if at.size:
            K.data[row][at[0]] += penalty
        else:  # no stored diagonal: insert one
            K = (K + sp.csr_matrix(([penalty], ([i], [i])), shape=K.shape)).tocsr()
    for g in groups:
        b[g] -= b[g].mean()
    return K, b


def compatible_boundary_flux(
    proj: Projection, nl: NeighbourList, F: np.ndarray, group: np.ndarray
) -> float:
    """Make the wall data of a closed group compatible (in place on ``proj.c_b``).

    The flux 1_c^T c_B is linear in the wall velocities u_B with gradient
    g_b = -(V G y)_b, y = R 1_c (the symmetric gradient at the wall particle);
    u_B -> u_B - (flux / |g|^2) g is the smallest change that makes it zero.
    Returns the flux removed.
    """
    flux = float(proj.c_b[group].sum())
    if flux == 0.0:
        return 0.0
    one = np.zeros(proj.space.R.shape[1])
    one[group] = 1.0
    y = proj.space.R @ one
    volume = np.ones(nl.n)
    g = -symmetric_gradient(nl, F, y, volume)
    g[proj.fluid] = 0.0
    norm2 = float((g * g).sum())
    if norm2 == 0.0:
        return 0.0
    proj.c_b -= flux / norm2 * proj.boundary_divergence(nl, F, g)
    return flux
