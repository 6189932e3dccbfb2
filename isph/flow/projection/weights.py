"""Antisymmetric pair weights: the one ingredient of the adjoint divergence and gradient.

Every pair (i, j) of neighbours with at least one fluid end carries a vector
F_ij = -F_ji.  From the same pairs (see :mod:`isph.flow.projection.galerkin`)

    (D u)_i = (1/V_i) sum_j F_ij . (u_j - u_i)        (difference divergence)
    (G p)_i = (1/V_i) sum_j (p_i + p_j) F_ij          (symmetric gradient)

and <D u, p>_V = -<u, G p>_V for *any* antisymmetric F, which is what makes the
projection non-expansive.  The weights only decide accuracy:

``none``
    F0_ij = V_i V_j grad_i W_ij (the plain kernel gradient).
``bonet``
    The symmetrised correction of Bonet & Lok (1999), Comput. Methods Appl.
    Mech. Engrg. 180:97,

        F_ij = (B_i + B_j)/2 F0_ij,   B_i = (sum_j V_j grad_i W_ij (x) (x_j - x_i))^-1,

    where a boundary (dummy) end takes the fluid end's B.  B's eigenvalues
    are clamped at ``MIN_EIGENVALUE`` (truncated supports at a free surface)
    and B = I on a particle with fewer than ``MIN_NEIGHBOURS`` neighbours.
``bonet0`` (default)
    ``bonet`` followed by the smallest antisymmetric change dF_ij = l_i - l_j
    (l = 0 off the pressure unknowns) that gives every pressure unknown an
    exact zero row sum, sum_j F_ij = 0, so that the symmetric gradient of a
    constant vanishes there: one graph-Laplacian solve per component,
    L_g l = -sum_j F_ij (Chiu, Wang, Hu & Jameson 2012, SIAM J. Sci. Comput.
    34:A2 use the global form of the same minimum-norm idea).

Weights live on the entries of the neighbour list (``nl.indptr``/``indices``),
one vector per directed pair, so every operator is a row loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numba import njit, prange

from ...config import threads_for
from ...neighbours import NeighbourList
from ...operators import small_adjugate
from ...poisson import solve
from ...poisson.operator import CSROperator
from ...registry import Registry
from .caches import PreconditionerCache
from .sparse import row_components

__all__ = [
    "MIN_EIGENVALUE",
    "MIN_NEIGHBOURS",
    "PAIR_WEIGHTS",
    "ZeroSumSolver",
    "bonet_lok_matrices",
    "first_moments",
    "kernel_pair_weights",
    "pair_weights",
    "zero_row_sums",
]

#: a moment matrix eigenvalue below this (1 in the bulk, ~1/2 across a free
#: surface) is raised to it: the inverse stays bounded on truncated supports
MIN_EIGENVALUE = 0.3
#: fewer neighbours than this (self excluded) and B = I: the moments of a spray
#: droplet say nothing about a gradient
MIN_NEIGHBOURS = {1: 2, 2: 6, 3: 12}

PAIR_WEIGHTS: Registry[Callable[..., np.ndarray]] = Registry("pair weights", argument="weights")


def kernel_pair_weights(
    nl: NeighbourList, kgf: np.ndarray, volume: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """F0_ij = V_i V_j grad_i W_ij on pairs with an `active` (fluid) end, else 0.

    `kgf` is :func:`isph.operators.kernel_gradient_factor` (grad_i W_ij = kgf x_ij).
    Returns (nnz, d).
    """
    F = np.empty((nl.nnz, nl.dim))
    threads_for(nl.nnz)
    _kernel_pairs(nl.indptr, nl.indices, nl.dx, kgf, volume, active, F)
    return F


@njit(cache=True, parallel=True)
def _kernel_pairs(indptr, indices, dx, kgf, vol, active, F):
    d = dx.shape[1]
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            w = vol[i] * vol[j] * kgf[p] if (active[i] or active[j]) and j != i else 0.0
            for a in range(d):
                F[p, a] = w * dx[p, a]


def bonet_lok_matrices(
    nl: NeighbourList, kgf: np.ndarray, volume: np.ndarray, fluid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """B_i, the regularised inverse moment matrix of every fluid particle (I elsewhere).

    Returns (B (n, d, d), regularised (n,) bool: clamped or identity).
    """
    d = nl.dim
    B = np.empty((nl.n, d, d))
    flag = np.zeros(nl.n, dtype=np.bool_)
    chunks = threads_for(nl.nnz)
    _moments(nl.indptr, nl.indices, nl.dx, kgf, volume, fluid, MIN_NEIGHBOURS[d], MIN_EIGENVALUE,
             B, flag, chunks)  # fmt: skip
    return B, flag


@njit(cache=True, parallel=True)
def _moments(indptr, indices, dx, kgf, vol, fluid, nmin, smin, B, flag, chunks):
    d = dx.shape[1]
    n = indptr.shape[0] - 1
    for c in prange(chunks):  # a block of rows a thread, its own moment matrix
        M = np.empty((d, d))
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            _moment_row(indptr, indices, dx, kgf, vol, fluid, nmin, smin, B, flag, M, i)


@njit(cache=True)
def _moment_row(indptr, indices, dx, kgf, vol, fluid, nmin, smin, B, flag, M, i):
    """B_i (and its flag) of row i, `M` the work matrix."""
    d = dx.shape[1]
    B[i] = 0.0
    for a in range(d):
        B[i, a, a] = 1.0
    if not fluid[i] or indptr[i + 1] - indptr[i] - 1 < nmin:
        flag[i] = fluid[i]
        return
    M[:] = 0.0
    for p in range(indptr[i], indptr[i + 1]):
        w = -vol[indices[p]] * kgf[p]  # V_j grad_i W_ij (x) (x_j - x_i), x_j - x_i = -dx
        for a in range(d):
            for b in range(d):
                M[a, b] += w * dx[p, a] * dx[p, b]
    if _smallest_eigenvalue(M) >= smin:
        _inverse(M, B[i])
        return
    lam, vec = np.linalg.eigh(M)
    for a in range(d):
        for b in range(d):
            s = 0.0
            for k in range(d):
                s += vec[a, k] * vec[b, k] / max(lam[k], smin)
            B[i, a, b] = s
    flag[i] = True


@njit(cache=True)
def _smallest_eigenvalue(M):
    """Smallest eigenvalue of a symmetric 1x1, 2x2 or 3x3 matrix (closed form)."""
    d = M.shape[0]
    if d == 1:
        return M[0, 0]
    if d == 2:
        h = 0.5 * (M[0, 0] + M[1, 1])
        g = 0.5 * (M[0, 0] - M[1, 1])
        return h - np.sqrt(g * g + M[0, 1] * M[0, 1])
    # trigonometric solution of the characteristic cubic (Smith 1961)
    q = (M[0, 0] + M[1, 1] + M[2, 2]) / 3.0
    p1 = M[0, 1] ** 2 + M[0, 2] ** 2 + M[1, 2] ** 2
    p2 = (M[0, 0] - q) ** 2 + (M[1, 1] - q) ** 2 + (M[2, 2] - q) ** 2 + 2.0 * p1
    if p2 <= 1e-30 * q * q:
        return q
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (M[0, 0] - q) / p, (M[1, 1] - q) / p, (M[2, 2] - q) / p
    b01, b02, b12 = M[0, 1] / p, M[0, 2] / p, M[1, 2] / p
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))  # fmt: skip
    r = min(1.0, max(-1.0, 0.5 * det))
    phi = np.arccos(r) / 3.0
    return q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)


@njit(cache=True)
def _inverse(M, out):
    """Inverse of a 1x1, 2x2 or 3x3 matrix by cofactors."""
    det = small_adjugate(M, out)
    for a in range(M.shape[0]):
        for b in range(M.shape[0]):
            out[a, b] /= det


def bonet_pair_weights(
    nl: NeighbourList, F0: np.ndarray, B: np.ndarray, fluid: np.ndarray
) -> np.ndarray:
    """F_ij = (B_i + B_j)/2 F0_ij, the fluid end's B on a fluid-boundary pair."""
    F = np.empty_like(F0)
    threads_for(nl.nnz)
    _bonet_pairs(nl.indptr, nl.indices, F0, B, fluid, F)
    return F


@njit(cache=True, parallel=True)
def _bonet_pairs(indptr, indices, F0, B, fluid, F):
    d = F0.shape[1]
    for row in prange(indptr.shape[0] - 1):
        i = np.int64(row)  # prange's index is unsigned: one integer type for bi, bj
        for p in range(indptr[i], indptr[i + 1]):
            j = np.int64(indices[p])
            bi = i if fluid[i] else j
            bj = j if fluid[j] else i
            for a in range(d):
                s = 0.0
                for b in range(d):
                    s += 0.5 * (B[bi, a, b] + B[bj, a, b]) * F0[p, b]
                F[p, a] = s


def zero_row_sums(
    nl: NeighbourList, F: np.ndarray, rows: np.ndarray, solver: ZeroSumSolver | None = None
) -> np.ndarray:
    """Add dF_ij = l_i - l_j (l = 0 off `rows`) so that sum_j F_ij = 0 on `rows` (in place).

    The change of smallest norm that does it: L_g l = -sum_j F_ij on `rows`, with
    L_g the graph Laplacian of the pairs (degree: every partner of i; off-diagonal
    -1 between two `rows`).  A group of `rows` with no partner outside it (a
    periodic box) makes L_g singular; its right-hand side then sums to zero (F is
    antisymmetric), so one value of l per group is pinned to 0 and the solution
    is exact.  `solver` (kept between steps) solves iteratively with a reused
    preconditioner and the last l as the start; without it a sparse direct solve.

    What the solve leaves (its residual, the row sums left) is then moved exactly
    out of the rows by :func:`_settle_row_sums`, an antisymmetric change along a
    spanning forest of the pairs: the row sums are zero to round-off whatever the
    solve's tolerance, which only decides how close F is to the smallest change.
    Returns l (n, d).
    """
    rows = np.asarray(rows, dtype=np.bool_)
    idx = np.flatnonzero(rows)
    lam = np.zeros((nl.n, nl.dim))
    if idx.size == 0:
        return lam
    L, inner = graph_laplacian(nl, rows)
    rhs = -row_sums(nl, F)[idx]
    if inner.any():
        _pin_closed_groups(L, inner, rhs)
    if solver is None:
        lam[idx] = spla.splu(L.tocsc()).solve(np.ascontiguousarray(rhs))
    else:
        lam[idx] = solver.solve(L, rhs, idx)
    threads_for(nl.nnz)
    _add_differences(nl.indptr, nl.indices, lam, F)
    _settle_row_sums(nl.indptr, nl.indices, rows, F)
    return lam


@dataclass
class ZeroSumSolver:
    """Iterative solves of the zero-sum graph Laplacian kept over steps.

    CG with an algebraic-multigrid preconditioner (reused while the rows stay
    the same, rebuilt every `max_age` steps) to a relative residual `rtol`,
    started from the last step's l of the same particles.  The residual left (the
    row sums left) is settled exactly afterwards (:func:`zero_row_sums`), so `rtol`
    decides only how near the change is to the smallest one.  The last step's l is
    a poor start (the row sums are the particles' disorder, which moves faster than
    its own size: the start's relative residual is 0.2-2), so every decade of `rtol`
    costs about 1.5 iterations: at nx 316, 10-12 a component at 1e-6, 4-6 at 1e-4.
    What the settling moves then stays small: at 1e-4 at most 1.3e-5 (Lagrangian
    cavity) and 1.8e-3 (Taylor-Green, one closed group settled through one root) of
    max |F|, against 8e-8 and 1.6e-5 at 1e-6 (``docs/benchmarks.md``).
    """

    rtol: float = 1e-4
    preconditioner: PreconditionerCache = field(
        default_factory=lambda: PreconditionerCache(max_age=20)
    )
    last: np.ndarray | None = None  # (n, d): l of every particle
    ids: np.ndarray | None = None  # the run's particle index of each particle (None: own)

    def solve(self, L: sp.csr_matrix, rhs: np.ndarray, idx: np.ndarray) -> np.ndarray:
        M, _ = self.preconditioner.get(L, "amg", idx if self.ids is None else self.ids[idx])
        out = np.empty_like(rhs)
        n_all = int(idx.max()) + 1
        start = self.last if self.last is not None and self.last.shape[0] >= n_all else None
        A = CSROperator(L, symmetric=True)  # a graph Laplacian: no symmetry test a solve
        for a in range(rhs.shape[1]):
            x0 = None if start is None else start[idx, a]
            res = solve(A, rhs[:, a], method="cg", preconditioner=M, x0=x0, rtol=self.rtol)
            if not res.converged:  # never accept a partial correction
                res.x = spla.splu(L.tocsc()).solve(rhs[:, a])
            out[:, a] = res.x
        return out

    def remember(self, lam: np.ndarray) -> None:
        self.last = lam.copy()

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays, meta = self.preconditioner.state_dict()
        arrays = {f"preconditioner.{k}": v for k, v in arrays.items()}
        if self.last is not None:
            arrays["last"] = self.last.copy()
        return arrays, {"preconditioner": meta}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        pre = "preconditioner."
        self.preconditioner.load_state_dict(
            {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)},
            meta.get("preconditioner") or {},
        )
        self.last = np.array(arrays["last"]) if "last" in arrays else None


def _pin_closed_groups(L: sp.csr_matrix, inner: np.ndarray, rhs: np.ndarray) -> None:
    """Pin l = 0 at one node of every connected group whose nodes are all `inner`
    (in place: its row and column become those of the identity)."""
    labels = row_components(L.indptr, L.indices, L.shape[0], square=True)  # union-find
    closed = np.ones(labels.max() + 1, dtype=bool)
    np.logical_and.at(closed, labels, inner)
    if not closed.any():
        return
    first = np.unique(labels, return_index=True)[1]
    pins = first[closed]
    _pin_rows(L.indptr, L.indices, L.data, pins)
    rhs[pins] = 0.0


def graph_laplacian(nl: NeighbourList, rows: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """(L_g, inner): the zero-sum graph Laplacian on the particles of `rows` (bool)
    and which of them have no partner outside `rows`.

    (L_g)_ii is i's number of partners (all of them), (L_g)_ij = -1 between two of
    `rows`; rows keep the list's column order.  The subset list's pattern
    (:meth:`~isph.neighbours.NeighbourList.subset_pattern`), then one fill, row by
    row in parallel, without the subset's dx and r.
    """
    idx, new_id, ptr = nl.subset_pattern(rows)
    inner = np.diff(ptr) == np.diff(nl.indptr)[idx]
    threads_for(nl.nnz)
    indices, data = _graph_laplacian(nl.indptr, nl.indices, idx, new_id, ptr)
    return sp.csr_matrix((data, indices, ptr), shape=(idx.size, idx.size)), inner


@njit(cache=True, parallel=True)
def _graph_laplacian(indptr, indices, idx, new_id, ptr):
    m = idx.size
    out_idx = np.empty(ptr[m], dtype=np.int32)
    out_val = np.empty(ptr[m])
    for k in prange(m):
        i = idx[k]
        degree = indptr[i + 1] - indptr[i] - 1
        q = ptr[k]
        for p in range(indptr[i], indptr[i + 1]):
            j = new_id[indices[p]]
            if j >= 0:
                out_idx[q] = j
                out_val[q] = degree if j == k else -1.0
                q += 1
    return out_idx, out_val


@njit(cache=True)
def _pin_rows(indptr, indices, data, pins):
    """The rows and columns of `pins` become the identity's (a symmetric pattern:
    a pin's column entries are found from its row's partners)."""
    for e in range(pins.size):
        i = pins[e]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            data[p] = 1.0 if j == i else 0.0
            if j != i:
                for q in range(indptr[j], indptr[j + 1]):
                    if indices[q] == i:
                        data[q] = 0.0


@njit(cache=True, parallel=True)
def _row_sums(indptr, F):
    out = np.zeros((indptr.shape[0] - 1, F.shape[1]))
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            for a in range(F.shape[1]):
                out[i, a] += F[p, a]
    return out


@njit(cache=True)
def _settle_row_sums(indptr, indices, rows, F):
    """Move the row sums r_i = sum_j F_ij left on `rows` out of them (in place).

    A breadth-first forest over the pairs between rows, rooted at every row with a
    partner outside the rows (a wall or free-surface particle, whose row sum is
    free) and, in a closed group, at its first row.  Leaves first, each row hands
    its row sum to its parent p: F_ip -= r_i, F_pi += r_i (antisymmetric), so r_i
    becomes 0 and r_p takes it on.  An open root hands it outside; a closed root
    keeps the group's total, which is zero to round-off (F antisymmetric).  The
    change on a pair is at most the sum of the row sums it carries: the residual of
    the solve, not the correction.
    """
    n = indptr.size - 1
    d = F.shape[1]
    r = np.zeros((n, d))
    for i in range(n):
        if rows[i]:
            for p in range(indptr[i], indptr[i + 1]):
                for a in range(d):
                    r[i, a] += F[p, a]
    up = np.full(n, -1, dtype=np.int64)  # the pair entry (i, parent) of every row
    order = np.empty(n, dtype=np.int64)
    seen = np.zeros(n, dtype=np.bool_)
    m = 0
    for i in range(n):  # the open roots: a partner outside the rows
        if rows[i]:
            for p in range(indptr[i], indptr[i + 1]):
                if not rows[indices[p]]:
                    up[i] = p
                    seen[i] = True
                    order[m] = i
                    m += 1
                    break
    head = 0
    start = 0
    while True:
        while head < m:  # breadth first from the queued roots
            i = order[head]
            head += 1
            for p in range(indptr[i], indptr[i + 1]):
                j = indices[p]
                if rows[j] and not seen[j]:
                    seen[j] = True
                    for q in range(indptr[j], indptr[j + 1]):
                        if indices[q] == i:
                            up[j] = q
                            break
                    order[m] = j
                    m += 1
        while start < n and (seen[start] or not rows[start]):
            start += 1
        if start == n:
            break
        seen[start] = True  # a closed group's root: no parent
        order[m] = start
        m += 1
    for k in range(m - 1, -1, -1):
        i = order[k]
        p = up[i]
        if p < 0:
            continue
        j = indices[p]
        for q in range(indptr[j], indptr[j + 1]):
            if indices[q] == i:
                for a in range(d):
                    F[p, a] -= r[i, a]
                    F[q, a] += r[i, a]
                break
        if rows[j]:
            for a in range(d):
                r[j, a] += r[i, a]


@njit(cache=True, parallel=True)
def _add_differences(indptr, indices, lam, F):
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                continue
            for a in range(F.shape[1]):
                F[p, a] += lam[i, a] - lam[j, a]


def row_sums(nl: NeighbourList, F: np.ndarray) -> np.ndarray:
    """sum_j F_ij of every row, (n, d)."""
    threads_for(nl.nnz)
    return _row_sums(nl.indptr, F)


def first_moments(nl: NeighbourList, F: np.ndarray, volume: np.ndarray) -> np.ndarray:
    """(1/V_i) sum_j F_ij (x) (x_j - x_i) of every row, (n, d, d) ([i, a, b]: F^a, x^b).

    The identity wherever the pair weights reproduce the gradient of a linear field.
    """
    out = np.zeros((nl.n, nl.dim, nl.dim))
    threads_for(nl.nnz)
    _first_moments(nl.indptr, nl.dx, F, out)
    return out / volume[:, None, None]


@njit(cache=True, parallel=True)
def _first_moments(indptr, dx, F, out):
    d = F.shape[1]
    for i in prange(indptr.shape[0] - 1):
        for p in range(indptr[i], indptr[i + 1]):
            for a in range(d):
                for b in range(d):
                    out[i, a, b] -= F[p, a] * dx[p, b]  # x_j - x_i = -dx


# --- the registered variants ----------------------------------------------------------


def _none(nl, kgf, volume, fluid, unknowns, solver):
    return kernel_pair_weights(nl, kgf, volume, fluid)


def _bonet(nl, kgf, volume, fluid, unknowns, solver):
    B, _ = bonet_lok_matrices(nl, kgf, volume, fluid)
    return bonet_pair_weights(nl, kernel_pair_weights(nl, kgf, volume, fluid), B, fluid)


def _bonet0(nl, kgf, volume, fluid, unknowns, solver):
    F = _bonet(nl, kgf, volume, fluid, unknowns, solver)
    lam = zero_row_sums(nl, F, unknowns, solver)
    if solver is not None:
        solver.remember(lam)
    return F


PAIR_WEIGHTS.add("bonet0", _bonet0)
PAIR_WEIGHTS.add("bonet", _bonet)
PAIR_WEIGHTS.add("none", _none)


def pair_weights(
    name: str,
    nl: NeighbourList,
    kgf: np.ndarray,
    volume: np.ndarray,
    fluid: np.ndarray,
    unknowns: np.ndarray,
    solver: ZeroSumSolver | None = None,
) -> np.ndarray:
    """The pair weights `name` (see the module docstring), (nnz, d).

    Parameters
    ----------
    nl : neighbour list of every particle (fluid and boundary)
    kgf : kernel gradient factor of every entry
    volume : V_i of every particle
    fluid : bool (n,), the fluid particles (pairs need a fluid end)
    unknowns : bool (n,), the pressure unknowns (their row sums vanish with bonet0)
    solver : ZeroSumSolver, optional
        Kept between steps (iterative zero-sum solves); default a direct solve.
    """
    return PAIR_WEIGHTS.get(name)(nl, kgf, volume, fluid, unknowns, solver)
