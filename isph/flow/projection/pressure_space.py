"""The pressure space: unknowns on the interior fluid, every other pressure extrapolated.

    p_all = R p_I + r

``p_I``
    The pressure unknowns: every fluid particle that is not on a free surface.
free-surface particles
    a Dirichlet value p_S (data, no unknown): the weight of the fluid between
    the particle and the surface, :func:`surface_pressure`.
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
from numba import njit, prange

from ...config import threads_for
from ...neighbours import NeighbourList
from ..walls import SlipReflections
from .dense import cholesky_solve, well_conditioned
from .sparse import from_entries

__all__ = [
    "FIT_RANGE",
    "MAX_CONDITION",
    "MIN_FIT",
    "PressureSpace",
    "pressure_space",
    "surface_pressure",
]

#: the dummy fit's smoothing length over h
FIT_RANGE = 1.6
#: fewest fluid particles for a linear fit, and for a quadratic one, by dimension
MIN_FIT = {1: 3, 2: 6, 3: 10}
MIN_FIT_QUADRATIC = {1: 5, 2: 12, 3: 20}
#: largest condition number of a fit's moment matrix: pressure (linear) fits, and the
#: ghost-velocity fits (quadratic in (x - x_b) / radius; a wall particle two layers deep
#: sees three rows of fluid whose far members the taper weighs little)
MAX_CONDITION = 1e6
MAX_CONDITION_GHOST = 1e10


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
    data : csr_matrix (n, n)
        How the surface pressures p_S enter r: the identity on surface rows and
        the fit weights of surface particles on boundary rows.
    ghost, wall_weight : csr_matrix (n, n), ndarray (n,)
        No-slip wall velocities: the quadratic fit of the fluid over the same
        neighbourhood, constrained to take the wall's value on the wall face,
        evaluated at the boundary particle, u_b = (ghost u)_b + wall_weight_b u_wall
        (:func:`isph.flow.walls.ghost_velocities`); on free-slip rows the fit without
        the constraint, evaluated at the mirror point (wall_weight 0).
    slip : SlipReflections or None
        The free-slip rows and their reflections.
    linear : int
        Boundary particles with a linear fit (the others have a Shepard fit).
    """

    unknowns: np.ndarray
    R: sp.csr_matrix
    offset: np.ndarray
    linear: int
    data: sp.csr_matrix
    ghost: sp.csr_matrix
    wall_weight: np.ndarray
    slip: SlipReflections | None = None

    @property
    def n_particles(self) -> int:
        return self.R.shape[0]

    def affine(
        self, acceleration: np.ndarray, rho: float, surface: np.ndarray | None = None
    ) -> np.ndarray:
        """r = rho (g - a_b) . offset_b + (data p_S) for the accelerations (n, d) of
        the boundary and the surface pressures `surface` (n,; zero off the surface)."""
        r = rho * np.einsum("ia,ia->i", acceleration, self.offset)
        return r if surface is None else r + self.data @ surface

    def extend(self, p_unknown: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Every particle's pressure from the unknowns and the affine part r."""
        return self.R @ p_unknown + r

    def volume_of(self, group: np.ndarray, volume: np.ndarray) -> np.ndarray:
        """Volumes of a group of unknowns (positions in p_I)."""
        return volume[self.unknowns[group]]


def pressure_space(
    nl: NeighbourList,
    fluid: np.ndarray,
    unknown: np.ndarray,
    boundary: np.ndarray,
    *,
    h: float,
    mirror_offsets: np.ndarray | None = None,
    slip: SlipReflections | None = None,
    data_rows: np.ndarray | None = None,
    pressure_data: np.ndarray | None = None,
) -> PressureSpace:
    """Build R and the affine offsets; see the module docstring.

    Parameters
    ----------
    nl : neighbour list of every particle (support * h)
    fluid, unknown, boundary : bool (n,)
        Fluid particles, pressure unknowns (fluid off the free surface), and the
        boundary particles whose pressure is extrapolated.
    h : smoothing length
    mirror_offsets : (n, d), optional
        x_m - x_b of every boundary particle's mirror image through the wall faces
        (:func:`isph.flow.walls.mirror_offsets`; the face point is halfway), for the
        ghost velocities.
    slip : SlipReflections, optional
        The free-slip boundary particles (:func:`isph.flow.walls.slip_reflections`):
        their ghost fits are evaluated at the mirror point, unconstrained.
    data_rows : bool (n,), optional
        Boundary particles whose own velocity is the data viscous terms read (open
        boundaries' buffers): no ghost fit.
    pressure_data : bool (n,), optional
        Boundary particles at p = 0 (a pressure outflow's buffer): no extrapolation.

    The fit reaches ``FIT_RANGE`` h, beyond one support: its fluid is gathered in
    two hops through fluid neighbours of the list (pair vectors add up hop by hop,
    so periodic images need no second search).
    """
    n, d = nl.n, nl.dim
    idx = np.flatnonzero(unknown)
    col = np.full(n, -1, dtype=np.int64)
    col[idx] = np.arange(idx.size)
    surface = np.flatnonzero(fluid & ~unknown)
    radius = nl.support * FIT_RANGE * h
    args = (*_gather_all(nl.indptr, nl.indices, nl.dx, boundary, fluid, radius), boundary)
    b_rows, b_cols, b_vals, offset, linear, _ = _fit(
        *args, np.zeros((n, d)), np.zeros(n, dtype=bool), 1, h, radius, MIN_FIT[d],
        MAX_CONDITION,
    )  # fmt: skip
    if pressure_data is not None:  # p = 0 there: no extrapolation, no offset
        b_rows, b_cols, b_vals = _without_rows(pressure_data, b_rows, b_cols, b_vals)
        offset[pressure_data] = 0.0
    on_unknown = unknown[b_cols]
    R = from_entries(np.r_[idx, b_rows[on_unknown]],
                     np.r_[np.arange(idx.size), col[b_cols[on_unknown]]],
                     np.r_[np.ones(idx.size), b_vals[on_unknown]], (n, idx.size))  # fmt: skip
    data = from_entries(np.r_[surface, b_rows[~on_unknown]], np.r_[surface, b_cols[~on_unknown]],
                        np.r_[np.ones(surface.size), b_vals[~on_unknown]], (n, n))  # fmt: skip
    ghost, wall_weight = sp.csr_matrix((n, n)), np.zeros(n)
    if mirror_offsets is not None:
        at_mirror = slip.mask(n) if slip is not None else np.zeros(n, dtype=bool)
        m_rows, m_cols, m_vals, _, _, wall_weight = _fit(
            *args, np.ascontiguousarray(mirror_offsets, float), at_mirror, 2, radius, radius,
            MIN_FIT_QUADRATIC[d], MAX_CONDITION_GHOST,
        )  # fmt: skip
        if data_rows is not None:  # their own velocity is the data: no ghost
            m_rows, m_cols, m_vals = _without_rows(data_rows, m_rows, m_cols, m_vals)
            wall_weight = np.where(data_rows, 0.0, wall_weight)
        ghost = from_entries(m_rows, m_cols, m_vals, (n, n))
    return PressureSpace(idx, R, offset, int(linear), data, ghost, wall_weight, slip)


def _without_rows(drop: np.ndarray, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray):
    """The entries (rows, cols, vals) whose row is not marked in `drop` (bool (n,))."""
    keep = ~drop[rows]
    return rows[keep], cols[keep], vals[keep]


@njit(cache=True)
def _gather(i, indptr, indices, dx, fluid, radius, stamp, js, dxs):
    """Fluid particles within `radius` of i reached in one or two hops through fluid
    (stamp marks them, stamp[i] = i on entry); returns how many, in js / dxs."""
    m = 0
    d = dx.shape[1]
    for p in range(indptr[i], indptr[i + 1]):
        k = indices[p]
        if not fluid[k]:
            continue
        if stamp[k] != i:
            stamp[k] = i
            js[m] = k
            for a in range(d):
                dxs[m, a] = dx[p, a]
            m += 1
        for q in range(indptr[k], indptr[k + 1]):
            j = indices[q]
            if not fluid[j] or stamp[j] == i:
                continue
            r2 = 0.0
            for a in range(d):
                v = dx[p, a] + dx[q, a]  # x_i - x_j = (x_i - x_k) + (x_k - x_j)
                r2 += v * v
            if r2 >= radius * radius:
                continue
            stamp[j] = i
            js[m] = j
            for a in range(d):
                dxs[m, a] = dx[p, a] + dx[q, a]
            m += 1
    return m


def _gather_all(indptr, indices, dx, target, fluid, radius):
    """:func:`_gather_rows` on all threads when the list is large."""
    chunks = threads_for(int(indices.shape[0]))
    return _gather_rows(indptr, indices, dx, _reaching(indptr, indices, target, fluid), fluid,
                        radius, chunks)  # fmt: skip


def _reaching(indptr, indices, target, fluid) -> np.ndarray:
    """The `target` rows with a fluid neighbour (the others gather nothing)."""
    has = np.add.reduceat(fluid[indices].astype(np.int64), indptr[:-1]) if indices.size else 0
    has = np.where(np.diff(indptr) > 0, has, 0)
    return np.flatnonzero(target & (has > 0))


@njit(cache=True, parallel=True)
def _gather_rows(indptr, indices, dx, rows, fluid, radius, chunks):
    """The fluid within `radius` of every row in `rows` (:func:`_gather`) as CSR:
    (ptr (n + 1,), particle indices, x_b - x_j (m, d)).  A counting pass sizes the
    arrays, a second one fills them (both fits of a row read the same gather); each
    of `chunks` threads takes every chunks-th row of `rows` (the rows with work are
    clustered) with its own marker array."""
    n = indptr.shape[0] - 1
    d = dx.shape[1]
    width = 0
    for i in range(n):
        width = max(width, indptr[i + 1] - indptr[i])
    cap = width * width + width
    ptr = np.zeros(n + 1, dtype=np.int64)
    for c in prange(chunks):
        stamp = np.full(n, -1, dtype=np.int64)
        js = np.empty(cap, dtype=np.int64)
        dxs = np.empty((cap, d))
        for t in range(c, rows.size, chunks):
            i = rows[t]
            ptr[i + 1] = _gather(i, indptr, indices, dx, fluid, radius, stamp, js, dxs)
    for i in range(n):
        ptr[i + 1] += ptr[i]
    out_j = np.empty(ptr[n], dtype=np.int64)
    out_dx = np.empty((ptr[n], d))
    for c in prange(chunks):
        stamp = np.full(n, -1, dtype=np.int64)
        for t in range(c, rows.size, chunks):
            i = rows[t]
            _gather(i, indptr, indices, dx, fluid, radius, stamp,
                    out_j[ptr[i] : ptr[i + 1]], out_dx[ptr[i] : ptr[i + 1]])  # fmt: skip
    return ptr, out_j, out_dx


def _fit(g_ptr, g_idx, g_dx, target, shift, at_mirror, order, scale, radius, nmin, maxcond):
    """:func:`_fit_rows` on all threads when the gather is large (rows are independent)."""
    chunks = threads_for(int(g_ptr[-1]))
    rows = np.flatnonzero(target & (np.diff(g_ptr) > 0))
    return _fit_rows(g_ptr, g_idx, g_dx, rows, chunks, shift, at_mirror, order, scale, radius,
                     nmin, maxcond)  # fmt: skip


@njit(cache=True, parallel=True)
def _fit_rows(g_ptr, g_idx, g_dx, rows, chunks, shift, at_mirror, order, scale, radius, nmin,
              maxcond):  # fmt: skip
    """Weights (row, fluid column, weight) that evaluate the kernel-weighted
    least-squares polynomial fit (degree `order`, 1 or 2) of the fluid around every
    row b of `rows` at x_b, falling back to a Shepard (constant) fit, and the offsets
    sum_j c_bj (x_b - x_j) (n, d).  The basis is in (x - x_b) / scale.

    Where shift_b != 0 the fit is constrained to pass through a wall value at
    x_b + shift_b / 2 (the face point between b and its mirror image); the weight of
    that value is returned per row (n,), zero elsewhere.  Where `at_mirror` the fit is
    evaluated at x_b + shift_b instead, without the constraint.  Row b's weights go to
    positions g_ptr[b]: of its gather, so the `chunks` threads (each every
    chunks-th row: the costly rows are clustered) fill them in the serial order."""
    n = g_ptr.shape[0] - 1
    d = g_dx.shape[1]
    m = 1 + d + (d * (d + 1) // 2 if order == 2 else 0)
    count = g_ptr[n]
    out_r = np.empty(count, dtype=np.int64)
    out_c = np.empty(count, dtype=np.int64)
    out_v = np.empty(count)
    off = np.zeros((n, d))
    wall_coef = np.zeros(n)
    linear = np.zeros(chunks, dtype=np.int64)
    for ch in prange(chunks):
        linear[ch] = _fit_block(g_ptr, g_idx, g_dx, rows[ch::chunks], shift, at_mirror, order,
                                scale, radius, nmin, maxcond, m, out_r, out_c, out_v, off,
                                wall_coef)  # fmt: skip
    return out_r, out_c, out_v, off, linear.sum(), wall_coef


@njit(cache=True)
def _fit_block(g_ptr, g_idx, g_dx, rows, shift, at_mirror, order, scale, radius, nmin, maxcond,
               m, out_r, out_c, out_v, off, wall_coef):  # fmt: skip
    """The fits of `rows` (:func:`_fit_rows`); returns how many were polynomial."""
    d = g_dx.shape[1]
    n_lin = 0
    M = np.empty((m, m))
    P = np.empty(m)
    at = np.zeros(m)
    at[0] = 1.0  # the basis at x_b itself
    pf = np.empty(m)
    xi = np.empty(d)
    e = np.empty(m)  # the fit's coefficients of P(0) and of the wall value
    zf = np.empty(m)
    L = np.empty((m, m))
    work = np.empty((m + 2, m))
    cap = 0
    for i in rows:
        cap = max(cap, g_ptr[i + 1] - g_ptr[i])
    B = np.empty((m, cap))  # the basis at every gathered particle, a row per function
    wv = np.empty(cap)  # and its taper weight
    for i in rows:
        c = g_ptr[i + 1] - g_ptr[i]
        k = g_ptr[i]
        js = g_idx[g_ptr[i] : g_ptr[i + 1]]
        dxs = g_dx[g_ptr[i] : g_ptr[i + 1]]
        wsum = 0.0
        for t in range(c):
            w = _taper(_norm(dxs, t) / radius)
            wv[t] = w
            wsum += w
            for a in range(d):
                xi[a] = -dxs[t, a] / scale  # (x_j - x_b) / scale
            _basis(xi, order, P)
            for a in range(m):
                B[a, t] = P[a]
        for a in range(m):  # M = B diag(w) B^T, one triangle (symmetric)
            for b in range(a, m):
                q = 0.0
                for t in range(c):
                    q += wv[t] * B[a, t] * B[b, t]
                M[a, b] = q
                M[b, a] = q
        fitted = 0  # the basis size of the fit used (0: Shepard)
        # degree `order`, else linear (the leading block of M), else Shepard
        for mo in (m, 1 + d):
            if fitted or c < (nmin if mo == m else min(nmin, d + 2)):
                continue
            Mo = M[:mo, :mo]
            if not well_conditioned(Mo, maxcond, work[: mo + 2, :mo]):
                continue
            # coef_j = w_j P_j . M^-1 P(xi): xi = 0 (at x_b) or the mirror point
            point = at
            if at_mirror[i]:
                for a in range(d):
                    xi[a] = shift[i, a] / scale
                _basis(xi, order, pf)
                point = pf
            if not cholesky_solve(Mo, point[:mo], L[:mo, :mo], e[:mo]):
                continue
            fitted = mo
            constrained = False
            for a in range(d):
                xi[a] = 0.5 * shift[i, a] / scale
                constrained = constrained or (shift[i, a] != 0.0 and not at_mirror[i])
            if constrained:  # P(x_f) . fit = u_wall (Lagrange multiplier)
                _basis(xi, order, pf)
                cholesky_solve(Mo, pf[:mo], L[:mo, :mo], zf[:mo])
                kappa = zf[0] / (pf[:mo] @ zf[:mo])
                for a in range(mo):
                    e[a] -= kappa * zf[a]
                wall_coef[i] = kappa
        n_lin += 1 if fitted > 0 else 0
        for t in range(c):
            if fitted:
                cf = 0.0
                for a in range(fitted):
                    cf += e[a] * B[a, t]
                cf *= wv[t]
            else:
                cf = wv[t] / wsum
            for a in range(d):
                off[i, a] += cf * dxs[t, a]  # c_bj (x_b - x_j)
            out_r[k] = i
            out_c[k] = js[t]
            out_v[k] = cf
            k += 1
    return n_lin


@njit(cache=True, inline="always")
def _basis(xi, order, out):
    """[1, xi_a, (order 2:) xi_a xi_b for a <= b] into out."""
    d = xi.shape[0]
    out[0] = 1.0
    for a in range(d):
        out[1 + a] = xi[a]
    if order == 2:
        k = 1 + d
        for a in range(d):
            for b in range(a, d):
                out[k] = xi[a] * xi[b]
                k += 1


@njit(cache=True, inline="always")
def _norm(dx, t):
    """|dx[t]| without a temporary array (one would be allocated per pair)."""
    s = 0.0
    for a in range(dx.shape[1]):
        s += dx[t, a] * dx[t, a]
    return np.sqrt(s)


@njit(cache=True, inline="always")
def _taper(s):
    """Wendland C2 taper (1 - s)^4 (1 + 4 s) on [0, 1]."""
    if s >= 1.0:
        return 0.0
    t = 1.0 - s
    return t * t * t * t * (1.0 + 4.0 * s)


def surface_pressure(
    normals: np.ndarray, delta: np.ndarray, rho: float, body_force: np.ndarray
) -> np.ndarray:
    """Surface pressures for p = 0 a distance delta beyond each surface particle.

    The surface particles sit half a spacing inside the fluid they stand for; the
    free surface p = 0 lies delta beyond them along the outward normal n.  The
    pressure the fluid layer in between carries under the body force g is

        p_s = rho delta max(0, -g . n_s),

    so a fluid at rest keeps the level and the pressure of its true surface
    (a hydrostatic column is exact), a vertical face carries none, and a surface
    facing down (the underside of a jet: free fall) none.  It is data, computed
    from g alone: taking -delta n . grad p from the last pressure instead feeds
    the surface value back into itself and made a dam-break front blow up.
    Returns (n,) over the rows of `normals` (zero where delta = 0).
    """
    load = -np.einsum("ia,a->i", normals, np.asarray(body_force, float))
    return rho * np.asarray(delta, float) * np.maximum(load, 0.0)
