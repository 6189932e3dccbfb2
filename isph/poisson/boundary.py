"""Boundary rows of the Poisson system and the gauge of floating problems.

Rows of the full system ``A u = b``:

* interior particle i: the Laplacian row, ``b_i = f_i``;
* Dirichlet particle i: ``u_i = g_i``.  Its column is eliminated from the
  other rows (``b_k -= a_ki g_i``), which keeps the system symmetric whenever
  the Laplacian block is, so CG and incomplete Cholesky remain usable;
* Robin particle i: ``u_i + delta_i n_i . grad u_i = g_i`` with the scheme's
  gradient, e.g. p = 0 a distance delta beyond a free-surface particle;
* Neumann particle i (outward unit normal n_i): the scheme's own row, either
  ``sum_j n_i . G_ij u_j = g_i`` with the Bonet-Lok corrected SPH gradient G
  (radial Laplacians) or the PDE collocated with a fit constrained by
  n . grad u = g (``consistent``; see
  :func:`isph.operators.neumann_laplacian_weights`).

A connected set of particles without a Dirichlet particle ("floating": all
Neumann, periodic, or no condition) has a singular system: u is fixed only up
to a constant, and a solution exists only if b is orthogonal to the left null
vector y (y^T A = 0).  The discrete data rarely are, so the incompatible part
is removed as a uniform shift of the source f,

    b' = b - lambda c,   c = 1 on the rows that carry f,

with lambda the one value that makes b' compatible.  One particle per floating
component is pinned (u_pin = 0, eliminated symmetrically), which makes the
system non-singular for every solver and preconditioner; a pinned solution of
a compatible b' satisfies the pin's own equation too.  lambda comes in closed
form, lambda = (y . b)/(y . c), where the scheme knows y; otherwise from a
second solve with the same pinned matrix and preconditioner: with
u_b = A_pin^{-1} b and u_c = A_pin^{-1} c, lambda = r_b / r_c, the ratio of
their residuals in the pin's original equation, and u = u_b - lambda u_c.
Finally the gauge is fixed by a zero volume-weighted mean.  No noise is ever
added to the diagonal.  The reported compatibility defect is
||lambda c|| / ||b||, the share of the data that had to be removed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit, prange

from ..arguments import as_field, as_indices, as_vectors
from ..config import threads_for
from ..errors import InputError
from ..neighbours import NeighbourList
from .laplacian import LaplacianOperators, NeumannRows

__all__ = [
    "BoundaryConditions",
    "Gauge",
    "assemble_rhs",
    "assemble_system",
    "compatibility_defect",
    "component_sums",
    "floating_gauge",
    "parse_boundary",
    "pin_residual",
    "pinned",
    "pinned_start",
    "shifted",
    "source_direction",
    "source_shift",
    "zero_mean",
]

ROW_LAPLACIAN, ROW_DIRICHLET, ROW_NEUMANN, ROW_ROBIN = 0, 1, 2, 3
NORMAL_TOLERANCE = 1e-6


@dataclass
class BoundaryConditions:
    """Validated boundary data: a row kind per particle plus values and normals."""

    kind: np.ndarray  # (n,) int8: ROW_LAPLACIAN / ROW_DIRICHLET / ROW_NEUMANN / ROW_ROBIN
    values: np.ndarray  # (n,) boundary value where kind != ROW_LAPLACIAN
    normals: np.ndarray  # (n, d), zero except on Neumann and Robin rows
    distance: np.ndarray  # (n,), the Robin length delta, zero elsewhere

    @property
    def dirichlet(self) -> np.ndarray:
        return self.kind == ROW_DIRICHLET

    @property
    def neumann(self) -> np.ndarray:
        return self.kind == ROW_NEUMANN

    @property
    def robin(self) -> np.ndarray:
        return self.kind == ROW_ROBIN

    @property
    def anchored(self) -> np.ndarray:
        """Rows that fix the level of u (Dirichlet and Robin)."""
        return (self.kind == ROW_DIRICHLET) | (self.kind == ROW_ROBIN)


def parse_boundary(n: int, d: int, dirichlet=None, neumann=None, robin=None) -> BoundaryConditions:
    """Validate the boundary conditions.

    ``dirichlet = (mask, values)``: u = values.
    ``neumann = (mask, normals, values)``: n . grad u = values.
    ``robin = (mask, normals, distances, values)``: u + delta n . grad u = values,
    e.g. p = 0 imposed a distance delta beyond a free-surface particle.

    Masks may be boolean (n,) or index arrays; values (and distances) are (n,)
    arrays (read at the masked particles), arrays with one entry per masked
    particle, or scalars.  Normals are outward and must be unit length.
    """
    kind = np.zeros(n, dtype=np.int8)
    values = np.zeros(n)
    normals = np.zeros((n, d))
    distance = np.zeros(n)
    specs = (
        ("dirichlet", dirichlet, ROW_DIRICHLET, ("mask", "values")),
        ("neumann", neumann, ROW_NEUMANN, ("mask", "normals", "values")),
        ("robin", robin, ROW_ROBIN, ("mask", "normals", "distances", "values")),
    )
    for name, spec, row, parts in specs:
        if spec is None:
            continue
        if not isinstance(spec, tuple | list) or len(spec) != len(parts):
            raise InputError(f"{name} must be a tuple ({', '.join(parts)})")
        idx = as_indices(spec[0], n, f"{name} mask")
        taken = kind[idx] != ROW_LAPLACIAN
        if taken.any():
            raise InputError(
                f"{name} mask overlaps another boundary condition at particle "
                f"{int(idx[np.argmax(taken)])}"
            )
        kind[idx] = row
        values[idx] = _masked_values(spec[-1], idx, n, f"{name} values")
        if len(parts) > 2:
            normals[idx] = _unit_normals(spec[1], idx, n, d, f"{name} normals")
        if len(parts) > 3:
            distance[idx] = _masked_values(spec[2], idx, n, f"{name} distances")
    return BoundaryConditions(kind, values, normals, distance)


def _unit_normals(nrm, idx: np.ndarray, n: int, d: int, name: str) -> np.ndarray:
    """Normals of the particles idx (given for all n particles, or one per index)."""
    nn = np.asarray(nrm, dtype=np.float64)
    nn = (
        as_vectors(nn, n, d, name)[idx] if nn.shape == (n, d) else as_vectors(nn, idx.size, d, name)
    )
    length = np.linalg.norm(nn, axis=1)
    bad = np.abs(length - 1.0) > NORMAL_TOLERANCE
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"{name} must be unit length; |n| = {length[k]:.6g} at particle {int(idx[k])}"
        )
    return nn


def _masked_values(vals, idx: np.ndarray, n: int, name: str) -> np.ndarray:
    """Values of the particles idx: a scalar, one per particle (n,) or one per index."""
    a = np.asarray(vals, dtype=np.float64)
    k = idx.size
    if a.ndim == 0 or (a.shape == (n,) and k != n):
        return as_field(a, n, name)[idx]
    if a.shape == (k,):
        return as_field(a, k, name)
    raise InputError(f"{name} must be a scalar, shape ({n},) or shape ({k},); got {a.shape}")


def assemble_system(
    nl: NeighbourList, ops: LaplacianOperators, bc: BoundaryConditions, f: np.ndarray
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Full system (A, b) from a scheme's operators and the boundary conditions.

    Robin rows read ``ops.gradient``: u_i + delta_i sum_j n_i . G_ij u_j = value.
    """
    data, b = _assemble(nl, ops, bc, f)
    A = sp.csr_matrix((data, nl.indices.copy(), nl.indptr.copy()), shape=(nl.n, nl.n))
    A.has_sorted_indices = True
    A.eliminate_zeros()  # eliminated Dirichlet columns and off-diagonals of Dirichlet rows
    return A, b


def assemble_rhs(
    nl: NeighbourList, ops: LaplacianOperators, bc: BoundaryConditions, f: np.ndarray
) -> np.ndarray:
    """The right-hand side b of :func:`assemble_system` alone (the same pass, the same
    values; no matrix built), for a system set up once and solved for many f."""
    return _assemble(nl, ops, bc, f)[1]


def _assemble(nl, ops, bc, f) -> tuple[np.ndarray, np.ndarray]:
    """(the matrix's values in the neighbour list's pattern, b)."""
    neu = ops.neumann
    if neu is None:
        if bc.neumann.any():
            raise InputError("the operators hold no Neumann rows, but there are Neumann particles")
        neu = NeumannRows(np.zeros(0), 0.0, np.zeros(nl.n))
    grad = ops.gradient
    if grad is None:
        if bc.robin.any():
            raise InputError("the operators hold no gradient, but there are Robin particles")
        grad = np.zeros((0, nl.dim))
    threads_for(nl.n)
    data = np.empty(nl.nnz)
    b = np.empty(nl.n)
    _rows(
        nl.indptr, nl.indices, ops.data, neu.data, neu.f_coef, neu.g_coef, grad,
        bc.kind, bc.values, bc.normals, bc.distance, f, data, b,
    )  # fmt: skip
    return data, b


@njit(cache=True, parallel=True)
def _rows(
    indptr, indices, lap, neu, f_coef, g_coef, grad, kind, values, normals, distance, f, data, b
):
    d = normals.shape[1]
    for i in prange(indptr.shape[0] - 1):
        k = kind[i]
        if k == ROW_LAPLACIAN:
            b[i] = f[i]
        elif k == ROW_NEUMANN:
            b[i] = f_coef * f[i] + g_coef[i] * values[i]
        else:
            b[i] = values[i]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if k == ROW_DIRICHLET:
                data[p] = 1.0 if j == i else 0.0
                continue
            if k == ROW_NEUMANN:
                a_ij = neu[p]
            elif k == ROW_ROBIN:
                s = 0.0
                for a in range(d):
                    s += normals[i, a] * grad[p, a]
                a_ij = distance[i] * s + (1.0 if j == i else 0.0)
            else:
                a_ij = lap[p]
            if kind[j] == ROW_DIRICHLET and j != i:
                b[i] -= a_ij * values[j]  # symmetric elimination of the known value
                a_ij = 0.0
            data[p] = a_ij


def _local(values: np.ndarray) -> np.ndarray:
    return values


@dataclass
class Gauge:
    """Floating components of a singular system and how their gauge is fixed.

    In one process `labels` covers every row and `pins` holds one row per
    component, in component order.  When the rows are spread over MPI ranks
    (:mod:`isph.poisson.distributed`) each rank's gauge covers its own rows:
    `pins` are the pins it holds, `pin_labels` their components, and `reduce`
    sums a per-component array over the ranks, so the helpers below return the
    same global values on every rank.
    """

    labels: np.ndarray  # (n,) component label, -1 for anchored particles
    count: int
    pins: np.ndarray  # one particle per floating component (held here)
    pin_labels: np.ndarray | None = None  # component of each pin; None: pins[c] pins c
    reduce: Callable[[np.ndarray], np.ndarray] = _local  # sum over ranks

    @property
    def floating(self) -> np.ndarray:
        return self.labels >= 0

    def pin_values(self, x: np.ndarray) -> np.ndarray:
        """x at the pin of each floating component, shape (count,)."""
        if self.pin_labels is None:
            return x[self.pins]
        out = np.zeros(self.count)
        out[self.pin_labels] = x[self.pins]
        return self.reduce(out)


def floating_gauge(nl: NeighbourList, bc: BoundaryConditions) -> Gauge | None:
    """Connected components of the neighbour graph holding no Dirichlet or Robin row.

    Returns None when every particle is connected to such an anchoring row.
    """
    ncomp, labels = connected_components(nl.indptr, nl.indices)
    anchored = np.zeros(ncomp, dtype=bool)
    anchored[labels[bc.anchored]] = True
    if anchored.all():
        return None
    relabel = np.full(ncomp, -1)
    relabel[~anchored] = np.arange(int((~anchored).sum()))
    lab = relabel[labels]
    # pin the first Laplacian-row particle of each component (any particle if none)
    count = int((~anchored).sum())
    pins = np.empty(count, dtype=np.int64)
    for c in range(count):
        members = np.flatnonzero(lab == c)
        interior = members[bc.kind[members] == 0]
        pins[c] = interior[0] if interior.size else members[0]
    return Gauge(lab, count, pins)


@njit(cache=True)
def _find(parent, i):  # pragma: no cover - numba
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@njit(cache=True)
def _components(indptr, indices):  # pragma: no cover - numba
    n = indptr.size - 1
    parent = np.arange(n)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            a, b = _find(parent, i), _find(parent, indices[p])
            if a != b:
                parent[max(a, b)] = min(a, b)
    labels = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):  # roots are their components' smallest members: labels by first member
        r = _find(parent, i)
        if r == i:
            labels[i] = count
            count += 1
        else:
            labels[i] = labels[r]
    return count, labels


def connected_components(indptr: np.ndarray, indices: np.ndarray) -> tuple[int, np.ndarray]:
    """(count, labels) of the undirected graph of a CSR pattern, numbered by each
    component's smallest member.

    Union-find in one pass over the pairs: at n = 1e6, nnz = 2e7 it replaces
    scipy's ``csgraph.connected_components``, whose conversions to a float
    matrix and its transpose took 1.7 s of a 13 s Poisson solve.
    """
    count, labels = _components(np.asarray(indptr, np.int64), np.asarray(indices, np.int64))
    return int(count), labels


def component_sums(gauge: Gauge, values: np.ndarray) -> np.ndarray:
    """Sum of `values` over each floating component, shape (count,)."""
    fl = gauge.floating
    return gauge.reduce(np.bincount(gauge.labels[fl], weights=values[fl], minlength=gauge.count))


def source_direction(bc: BoundaryConditions | np.ndarray, f_coef: float) -> np.ndarray:
    """c: 1 on the rows that carry f (Laplacian rows, and Neumann rows with f_coef).

    `bc` is the boundary conditions or their row kinds.
    """
    kind = bc.kind if isinstance(bc, BoundaryConditions) else np.asarray(bc)
    c = (kind == ROW_LAPLACIAN).astype(np.float64)
    c[kind == ROW_NEUMANN] = f_coef
    return c


def source_shift(gauge: Gauge, y: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """lambda = (y . b) / (y . c) per floating component (y the left null vector)."""
    yc = component_sums(gauge, y * c)
    if np.any(yc == 0.0):
        raise InputError(
            "a floating component has no row carrying f to absorb the compatibility "
            "defect; add a Dirichlet particle"
        )
    return component_sums(gauge, y * b) / yc


def pin_residual(gauge: Gauge, A: sp.csr_matrix, u: np.ndarray, b: np.ndarray) -> np.ndarray:
    """b_k - (A u)_k at the pin of each floating component, with the unpinned A."""
    rows = A[gauge.pins]
    return b[gauge.pins] - rows @ u


def shifted(gauge: Gauge, b: np.ndarray, lam: np.ndarray, c: np.ndarray) -> np.ndarray:
    """b - lambda c on the floating components."""
    out = b.copy()
    fl = gauge.floating
    out[fl] -= lam[gauge.labels[fl]] * c[fl]
    return out


def compatibility_defect(gauge: Gauge, b: np.ndarray, lam: np.ndarray, c: np.ndarray) -> float:
    """||lambda c|| / ||b|| over the floating particles: the share of b removed."""
    fl = gauge.floating
    removed, total = np.sqrt(
        gauge.reduce(np.array([np.sum((lam[gauge.labels[fl]] * c[fl]) ** 2), np.sum(b[fl] ** 2)]))
    )
    return float(removed / total) if total > 0 else 0.0


def zero_mean(gauge: Gauge, u: np.ndarray, volume: np.ndarray) -> np.ndarray:
    """Shift u on each floating component to a zero volume-weighted mean."""
    mean = component_sums(gauge, u * volume) / component_sums(gauge, volume)
    out = u.copy()
    fl = gauge.floating
    out[fl] -= mean[gauge.labels[fl]]
    return out


def pinned(A: sp.csr_matrix, pins: np.ndarray, *, symmetric: bool = False) -> sp.csr_matrix:
    """Copy of A with each pin row replaced by the identity row.

    With ``symmetric=True`` the pin columns are cleared too (u_pin = 0 is then
    eliminated like a Dirichlet value), which keeps a symmetric A symmetric.
    """
    keep = np.ones(A.shape[0])
    keep[pins] = 0.0
    K = sp.diags(keep)
    B = K @ A @ K if symmetric else K @ A
    out = (B + sp.csr_matrix((np.ones(pins.size), (pins, pins)), shape=A.shape)).tocsr()
    out.sort_indices()
    return out


def pinned_start(gauge: Gauge, x0: np.ndarray) -> np.ndarray:
    """Shift x0 on each floating component so that it is zero at the pin."""
    out = x0.copy()
    fl = gauge.floating
    out[fl] -= gauge.pin_values(x0)[gauge.labels[fl]]
    return out
