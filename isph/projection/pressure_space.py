"""The pressure space: unknowns on the interior fluid, every other pressure extrapolated.

    p_all = R p_I + r

``p_I``
    The pressure unknowns: every fluid particle that is not on a free surface.
free-surface particles
    p = 0 (a Dirichlet value: no unknown, no row).
boundary (dummy) particles
    a kernel-weighted linear least-squares fit of the fluid pressures around
    the particle, evaluated there, with the data shifted as Adami, Hu & Adams
    (2012), J. Comput. Phys. 231:7057, eq. (27) shift it,

        q_j = p_j + rho (g - a_b) . (x_b - x_j),

    so that a hydrostatic (or uniformly accelerated) pressure is reproduced
    exactly even where the fit falls back to a Shepard (constant) fit: a
    neighbourhood with fewer than ``MIN_FIT`` fluid particles or a moment
    matrix with condition number above ``MAX_CONDITION``.  The fit uses fluid
    within ``FIT_RANGE`` h (in units of the kernel support), so a dummy two
    layers deep still sees two rows of fluid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit

from ..neighbours import NeighbourList, find_neighbours
from ..operators import apply_weights

__all__ = ["FIT_RANGE", "MAX_CONDITION", "MIN_FIT", "PressureSpace", "pressure_space"]

#: the dummy fit's smoothing length over h
FIT_RANGE = 1.6
#: fewest fluid particles for a linear fit, by dimension
MIN_FIT = {1: 3, 2: 6, 3: 10}
#: largest condition number of a linear fit's moment matrix
MAX_CONDITION = 1e6


@dataclass
class PressureSpace:
    """p_all = R p_I + r over every particle.

    Attributes
    ----------
    unknowns : ndarray of int
        Particle indices of the unknowns p_I.
    R : csr_matrix (n, n_I)
    offset : ndarray (n, d)
        sum_j c_bj (x_b - x_j) of every boundary row b (c_bj its fit weights), so
        that Adami's shift is r_b = rho (g - a_b) . offset_b.
    linear : int
        Boundary particles with a linear fit (the others have a Shepard fit).
    """

    unknowns: np.ndarray
    R: sp.csr_matrix
    offset: np.ndarray
    linear: int

    @property
    def n_particles(self) -> int:
        return self.R.shape[0]

    def affine(self, acceleration: np.ndarray, rho: float) -> np.ndarray:
        """r = rho (g - a_b) . offset_b for the accelerations (n, d) of the boundary."""
        return rho * np.einsum("ia,ia->i", acceleration, self.offset)

    def extend(self, p_unknown: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Every particle's pressure from the unknowns and the affine part r."""
        return self.R @ p_unknown + r

    def volume_of(self, group: np.ndarray, volume: np.ndarray) -> np.ndarray:
        """Volumes of a group of unknowns (positions in p_I)."""
        return volume[self.unknowns[group]]


def pressure_space(
    x: np.ndarray,
    nl: NeighbourList,
    fluid: np.ndarray,
    unknown: np.ndarray,
    boundary: np.ndarray,
    *,
    h: float,
    support: float,
    periodic: np.ndarray | None = None,
    box: tuple[np.ndarray, np.ndarray] | None = None,
) -> PressureSpace:
    """Build R and r; see the module docstring.

    Parameters
    ----------
    x : (n, d) positions; nl : their neighbour list (support * h)
    fluid, unknown, boundary : bool (n,)
        Fluid particles, pressure unknowns (fluid off the free surface), and the
        boundary particles whose pressure is extrapolated.
    periodic, box : as for :func:`~isph.neighbours.find_neighbours`
    """
    n, d = x.shape
    idx = np.flatnonzero(unknown)
    col = np.full(n, -1, dtype=np.int64)
    col[idx] = np.arange(idx.size)
    rows = [idx]
    cols = [np.arange(idx.size)]
    vals = [np.ones(idx.size)]
    offset = np.zeros((n, d))
    linear = 0
    # boundary particles that touch fluid, and the fluid within two supports of them
    ones = np.ones(nl.nnz)
    near_b = boundary & (apply_weights(nl, ones, fluid.astype(float)) > 0)
    if near_b.any():
        hop1 = fluid & (apply_weights(nl, ones, near_b.astype(float)) > 0)
        hop2 = fluid & (apply_weights(nl, ones, hop1.astype(float)) > 0)
        pick = near_b | hop1 | hop2
        sub = np.flatnonzero(pick)
        he = FIT_RANGE * h
        nle = find_neighbours(x[sub], he, support=support, periodic=periodic, box=box)
        b_rows, b_cols, b_vals, b_off, n_lin = _fit(
            nle.indptr, nle.indices, nle.dx, nle.r, near_b[sub], fluid[sub], col[sub],
            h, support * he, MIN_FIT[d], MAX_CONDITION,
        )  # fmt: skip
        rows.append(sub[b_rows])
        cols.append(b_cols)
        vals.append(b_vals)
        offset[sub] = b_off
        linear = int(n_lin)
    R = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, idx.size)
    )
    return PressureSpace(idx, R, offset, linear)


@njit(cache=True)
def _fit(indptr, indices, dx, dist, target, fluid, col, h, radius, nmin, maxcond):
    """Rows of R (unknown columns only) and the offsets of every `target` row."""
    n = indptr.shape[0] - 1
    d = dx.shape[1]
    m = d + 1
    nnz = 0
    for i in range(n):
        if target[i]:
            nnz += indptr[i + 1] - indptr[i]
    out_r = np.empty(nnz, dtype=np.int64)
    out_c = np.empty(nnz, dtype=np.int64)
    out_v = np.empty(nnz)
    off = np.zeros((n, d))
    M = np.empty((m, m))
    P = np.empty(m)
    k = 0
    n_lin = 0
    for i in range(n):
        if not target[i]:
            continue
        M[:] = 0.0
        wsum = 0.0
        count = 0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if not fluid[j]:
                continue
            w = _taper(dist[p] / radius)
            wsum += w
            count += 1
            P[0] = 1.0
            for a in range(d):
                P[a + 1] = -dx[p, a] / h  # (x_j - x_b) / h
            for a in range(m):
                for b in range(m):
                    M[a, b] += w * P[a] * P[b]
        if wsum == 0.0:
            continue
        use_linear = False
        e0 = np.zeros(m)
        if count >= nmin:
            lam = np.linalg.eigvalsh(M)
            if lam[0] > 0.0 and lam[-1] <= maxcond * lam[0]:
                use_linear = True
                rhs = np.zeros(m)
                rhs[0] = 1.0
                e0 = np.linalg.solve(M, rhs)  # coef_j = w_j P_j . M^-1 e_0
        n_lin += use_linear
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if not fluid[j]:
                continue
            w = _taper(dist[p] / radius)
            if use_linear:
                c = e0[0]
                for a in range(d):
                    c += e0[a + 1] * (-dx[p, a] / h)
                c *= w
            else:
                c = w / wsum
            for a in range(d):
                off[i, a] += c * dx[p, a]  # c_bj (x_b - x_j)
            if col[j] >= 0:
                out_r[k] = i
                out_c[k] = col[j]
                out_v[k] = c
                k += 1
    return out_r[:k], out_c[:k], out_v[:k], off, n_lin


@njit(cache=True, inline="always")
def _taper(s):
    """Wendland C2 taper (1 - s)^4 (1 + 4 s) on [0, 1]."""
    if s >= 1.0:
        return 0.0
    t = 1.0 - s
    return t * t * t * t * (1.0 + 4.0 * s)
