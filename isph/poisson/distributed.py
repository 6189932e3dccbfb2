"""The petsc backend's particle pipeline: partition, per-rank assembly, PETSc solve.

Under ``mpiexec -n P`` every rank calls :func:`isph.poisson.solve_poisson`
with the same (all) particles and ``backend="petsc"``; in one process P = 1.
Each rank

1. takes its block of the Morton order (:mod:`isph.poisson.partition`) and
   finds its halo: the other ranks' particles within the kernel support;
2. builds the Laplacian operators of its own rows only
   (:class:`~isph.poisson.laplacian.LaplacianScheme`, halo rows skipped) and
   assembles them with their boundary rows (:func:`~isph.poisson.boundary.assemble_system`):
   the same rows, bit for bit, as the one-process matrix;
3. hands them to PETSc as its rows of an MPIAIJ matrix (global row = Morton
   position), row-scaled by sign(diag) (:mod:`isph.poisson.petsc`);
4. finds the floating components across ranks (local union-find, then one
   exchange of the component labels met at the block borders) and gauges
   them as the scipy path does (:mod:`isph.poisson.floating`);
5. solves, through a fallback chain if one is given (its Krylov links as
   PETSc KSPs on the same matrix; the direct link is skipped: it factorises a
   matrix held whole in one process), and gathers the solution in the
   caller's particle order.

The solve follows the scipy pipeline's conventions
(:func:`~isph.poisson.problem.solve_on_neighbours`): the homogeneous form
(Dirichlet rows and start values zeroed, the values put back after), rtol
relative to the data of the rows with unknowns, a right-hand side outside
[2^-200, 2^200] solved scaled by a power of two.  Input errors found on one
rank (particles without neighbours, empty or non-finite rows) are raised on
every rank, so no rank is left waiting.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..kernels import get_kernel
from .backends import BACKENDS, Backend
from .boundary import (
    ROW_DIRICHLET,
    ROW_LAPLACIAN,
    ROW_NEUMANN,
    BoundaryConditions,
    Gauge,
    assemble_system,
    connected_components,
    source_direction,
)
from .fallback import ChainedSolves, KrylovLink, Link, LinkSkipped, run_links
from .floating import solve_floating
from .laplacian import LAPLACIANS
from .options import SolverOptions
from .partition import LocalParticles, Partition, local_particles, partition
from .petsc import (
    KSP_TYPES,
    PC_TYPES,
    PetscKrylov,
    aij_matrix,
    allgather,
    matvec,
    missing,
    petsc,
    row_scaled,
    row_signs,
    solve_petsc,
)
from .problem import PoissonSetup, lonely_error, lonely_particles
from .result import PoissonResult
from .solvers import SolveResult, rhs_scale, unscaled, warn_unconverged
from .system import check_rows, with_dirichlet_values

__all__ = ["LocalSystem", "PetscPinned", "distributed_gauge", "solve_distributed"]

_NONE = np.iinfo(np.int64).max  # "no particle" in minimum reductions


def collectively(mpi: Any, work: Callable[[], Any]) -> Any:
    """Run `work` on every rank; if it raised an InputError on any, raise it on all
    (a :class:`~isph.errors.NeighbourError` with the particles it names)."""
    try:
        out, error = work(), None
    except InputError as exc:
        out, error = None, exc
    sent = None if error is None else (type(error), str(error), getattr(error, "particles", None))
    first = next((e for e in mpi.allgather(sent) if e is not None), None)
    if first is None:
        return out
    if error is not None:
        raise error
    kind, message, particles = first
    raise kind(message) if particles is None else kind(message, particles)


def _restrict(bc: BoundaryConditions, ids: np.ndarray, kind: np.ndarray) -> BoundaryConditions:
    return BoundaryConditions(kind, bc.values[ids], bc.normals[ids], bc.distance[ids])


@dataclass
class LocalSystem:
    """A rank's rows of the Poisson system.

    Attributes
    ----------
    rows : csr_matrix (m, N)
        Its rows of A, columns numbered by global position.
    rhs : ndarray (m,)
    kind : ndarray (m,)
        Row kinds (:data:`~isph.poisson.boundary.ROW_LAPLACIAN`, ...).
    left_null : ndarray (m,) or None
        The scheme's left null vector on these rows, where it has one.
    f_coef : float
        The weight of f on Neumann rows (:class:`~isph.poisson.laplacian.NeumannRows`).
    """

    rows: sp.csr_matrix
    rhs: np.ndarray
    kind: np.ndarray
    left_null: np.ndarray | None
    f_coef: float


def assemble_local(setup: PoissonSetup, local: LocalParticles, position: np.ndarray) -> LocalSystem:
    """This rank's rows: the scheme on the local particles, halo rows skipped.

    Halo rows are marked Dirichlet for the scheme (which builds no operator
    for Dirichlet rows) and plain Laplacian rows for the assembly, except the
    halo's true Dirichlet particles, whose columns are eliminated as in one
    process; the halo rows are then dropped.
    """
    s, ids, halo = setup, local.ids, local.halo
    kind = s.bc.kind[ids]
    build_bc = _restrict(s.bc, ids, np.where(halo, ROW_DIRICHLET, kind).astype(np.int8))
    rows_bc = _restrict(
        s.bc, ids, np.where(halo & (kind != ROW_DIRICHLET), ROW_LAPLACIAN, kind).astype(np.int8)
    )
    rho = None if s.density is None else s.density[ids]
    ops = LAPLACIANS.get(s.laplacian).build(
        local.neighbours, s.volume[ids], rho, get_kernel(s.kernel), build_bc,
        bool(build_bc.robin.any()),
    )  # fmt: skip
    A, b = assemble_system(local.neighbours, ops, rows_bc, s.f[ids])
    rows = sp.csr_matrix(A[local.rows]) if halo.any() else A  # else: every row is own
    own = ids[local.rows]
    check_rows(rows, kind[local.rows], s.h[own], s.volume[own], index=own)
    columns = position[ids]
    rows = sp.csr_matrix((rows.data, columns[rows.indices], rows.indptr),
                         shape=(local.rows.size, position.size))  # fmt: skip
    if np.any(np.diff(columns) < 0):  # the global numbering reorders the columns
        rows.sort_indices()
    y = None if ops.left_null is None else ops.left_null[local.rows]
    f_coef = ops.neumann.f_coef if ops.neumann is not None else 0.0
    return LocalSystem(rows, b[local.rows], kind[local.rows], y, f_coef)


def _op(name: str) -> Any:
    from mpi4py import MPI  # with petsc4py: the optional dependencies of this backend

    return getattr(MPI, name)


def _reduce(mpi: Any, values: np.ndarray, op: str) -> np.ndarray:
    """Element-wise reduction (``"SUM"``, ``"MIN"``, ...) of an array over the ranks."""
    send = np.ascontiguousarray(values)
    out = np.empty_like(send)
    mpi.Allreduce(send, out, op=_op(op))
    return out


def _sum(mpi: Any) -> Callable[[np.ndarray], np.ndarray]:
    return lambda values: _reduce(mpi, np.asarray(values, dtype=np.float64), "SUM")


def _union(mpi: Any, local: np.ndarray) -> np.ndarray:
    """Sorted union of the ranks' integer arrays."""
    return np.unique(np.concatenate(mpi.allgather(np.unique(local))))


def _merge_labels(rep: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """Each local component's global label: the smallest global position in the
    global component, from the (component label, border particle) pairs of all
    ranks (union-find on the pairs)."""
    if pairs.size == 0:
        return rep
    nodes, inv = np.unique(pairs, return_inverse=True)
    inv = inv.reshape(pairs.shape)
    order = np.argsort(inv[:, 0], kind="stable")
    indptr = np.searchsorted(inv[order, 0], np.arange(nodes.size + 1))
    count, comp = connected_components(indptr, inv[order, 1])
    low = np.full(count, _NONE)
    np.minimum.at(low, comp, nodes)
    at = np.minimum(np.searchsorted(nodes, rep), nodes.size - 1)
    met = nodes[at] == rep
    out = rep.copy()
    out[met] = low[comp[at[met]]]
    return out


def distributed_gauge(
    local: LocalParticles, kind: np.ndarray, anchored: np.ndarray, gid: np.ndarray, mpi: Any
) -> Gauge | None:
    """Floating components of the distributed neighbour graph (None: every one anchored).

    Parameters
    ----------
    local : LocalParticles
    kind, anchored : ndarray (m,)
        Row kinds of the own rows and which of them fix the level of u.
    gid : ndarray
        Global position of each local particle.
    mpi : mpi4py communicator

    Notes
    -----
    Components of the local graph (own and halo particles) are labelled by
    their smallest global position; a component may go on through the halo,
    so the labels of the particles at the block borders (halo particles and own
    particles with a halo neighbour) are exchanged and merged.  The pin of a
    component is its Laplacian-row particle of smallest global position (any
    particle if it has none); the gauged solution does not depend on the pin.
    """
    nl = local.neighbours
    count, labels = connected_components(nl.indptr, nl.indices)
    rep = np.full(count, _NONE)
    np.minimum.at(rep, labels, gid)
    halo = local.halo
    border = halo.copy()
    if halo.any():  # one rank has no border
        border[nl.rows()[halo[nl.indices]]] = True
    pairs = np.stack([rep[labels[border]], gid[border]], axis=1)
    final = _merge_labels(rep, np.concatenate(mpi.allgather(pairs)))
    label = final[labels[local.rows]]
    fixed = _union(mpi, label[anchored])
    ids = _union(mpi, np.setdiff1d(label, fixed))
    if ids.size == 0:
        return None
    lab = np.full(label.size, -1)
    fl = np.isin(label, ids)
    lab[fl] = np.searchsorted(ids, label[fl])
    own = gid[local.rows]
    best = np.full((2, ids.size), _NONE)
    inner = fl & (kind == ROW_LAPLACIAN)
    np.minimum.at(best[0], lab[inner], own[inner])
    np.minimum.at(best[1], lab[fl], own[fl])
    best = _reduce(mpi, best, "MIN")
    pin_at = np.where(best[0] < _NONE, best[0], best[1])
    pins = np.flatnonzero(np.isin(own, pin_at))
    return Gauge(lab, int(ids.size), pins, lab[pins], _sum(mpi))


class _PetscSolves:
    """The solves of one Poisson problem on one PETSc matrix: the requested KSP, or
    a fallback chain whose Krylov links are KSPs of their own.

    Each KSP is set up (its preconditioner built) once, at its first solve, and
    kept for the problem's later solves (a floating problem's gauge and polish
    solves).  With a chain, the solves after the first start at the link that
    solved it (:class:`~isph.poisson.fallback.ChainedSolves`); the direct link
    is skipped, since it factorises a matrix held whole in one process, and
    these rows are spread over the ranks.  Unconverged solves warn
    (:class:`~isph.poisson.ConvergenceWarning`) once.
    """

    def __init__(self, matrix: Any, solver: SolverOptions) -> None:
        self.matrix, self.solver = matrix, solver
        self.chained = None if solver.fallback is None else ChainedSolves(solver.fallback)
        self.ksps: dict[str, PetscKrylov] = {}

    @property
    def fallbacks(self) -> list[str]:
        return [] if self.chained is None else self.chained.fallbacks

    @property
    def setup_seconds(self) -> float:
        return sum(k.setup_seconds for k in self.ksps.values())

    def _ksp(self, link: KrylovLink, requested: bool) -> PetscKrylov:
        if link.name not in self.ksps:
            settings = dataclasses.replace(
                self.solver, method=link.method, preconditioner=link.preconditioner,
                maxiter=link.maxiter, options=self.solver.options if requested else None,
                stagnation=link.stagnation, fallback=None,
            )  # fmt: skip
            self.ksps[link.name] = PetscKrylov(self.matrix, settings)
        return self.ksps[link.name]

    def solve(self, b: np.ndarray, x0: np.ndarray | None, callback=None) -> SolveResult:
        """Solve with this rank's rows of the (row-scaled) right-hand side."""
        s = self.solver
        if self.chained is None:
            link = KrylovLink(s.method, s.preconditioner, s.maxiter, stagnation=None)
            return warn_unconverged(self._ksp(link, True).solve(b, x0, callback), stacklevel=3)
        requested, links = self.chained.chain.plan(
            s.method, s.preconditioner, s.maxiter, self.chained.start, "petsc"
        )

        def attempt(link: Link, start: np.ndarray | None) -> SolveResult:
            if not isinstance(link, KrylovLink):
                raise LinkSkipped("the rows are spread over the MPI ranks (petsc pipeline)")
            return self._ksp(link, link is requested).solve(b, start, callback)

        return self.chained.record(run_links(links, requested, x0, attempt))

    def destroy(self) -> None:
        """Free the KSPs (not the matrix)."""
        for ksp in self.ksps.values():
            ksp.destroy()


@dataclass
class PetscPinned:
    """:class:`~isph.poisson.floating.PinnedSystem` on PETSc matrices across ranks.

    Vectors are this rank's rows; `matrix` is S A and `solves` solve
    S' A_pin with S' = S except 1 at the pins (their rows are identity rows).
    """

    matrix: Any
    solves: _PetscSolves
    signs: np.ndarray
    pin_signs: np.ndarray
    gauge: Gauge
    pinned_matrix: Any

    def solve(self, rhs: np.ndarray, x0: np.ndarray | None, callback=None) -> SolveResult:
        return self.solves.solve(self.pin_signs * rhs, x0, callback)

    def pin_residual(self, u: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        return self.gauge.pin_values(rhs - matvec(self.matrix, u) / self.signs)

    def pinned_residual_norm(self, u: np.ndarray, rhs: np.ndarray) -> float:
        return self.norm(self.pin_signs * rhs - matvec(self.pinned_matrix, u))

    def norm(self, v: np.ndarray) -> float:
        return float(np.sqrt(self.gauge.reduce(np.array([v @ v]))[0]))


def _check_symmetric(mat: Any, rows: sp.csr_matrix, method: str, mpi: Any) -> None:
    """cg needs S A symmetric: PETSc's test, relative to the largest entry as isph's."""
    if not KSP_TYPES.get(method).symmetric_only:
        return
    biggest = mpi.allreduce(float(np.abs(rows.data).max(initial=0.0)), op=_op("MAX"))
    if not mat.isSymmetric(tol=1e-10 * biggest):
        raise InputError(
            f"method={method!r} needs a symmetric matrix and A is not symmetric; "
            "use method='qmr', 'gmres' or 'bicgstab'"
        )


@dataclass
class _Distributed:
    """A rank's share of a Poisson problem, assembled and handed to PETSc."""

    part: Partition
    owned: np.ndarray  # caller's indices of the own particles, in global order
    system: LocalSystem
    signs: np.ndarray  # sign(diag) of the own rows
    matrix: Any  # PETSc MPIAIJ of the row-scaled system
    gauge: Gauge | None
    timings: dict[str, float]


def _distribute(s: PoissonSetup, comm: Any, mpi: Any) -> _Distributed:
    """Partition, halo, own rows, PETSc matrix and gauge (steps 1-4 of the module docstring)."""
    t0 = time.perf_counter()
    part: Partition = collectively(mpi, lambda: partition(s.points, comm.getSize()))
    owned = part.owned(comm.getRank())
    local = collectively(
        mpi, lambda: local_particles(s.points, s.h, s.support, owned, s.periodic, s.box)
    )
    t_nl = time.perf_counter() - t0

    def check_lonely():
        lonely = owned[lonely_particles(local.neighbours.counts()[local.rows],
                                        s.bc.dirichlet[owned])]  # fmt: skip
        if lonely.size:
            raise lonely_error(lonely, s.h[lonely[0]], s.support)

    collectively(mpi, check_lonely)
    t1 = time.perf_counter()
    position = part.position
    system = collectively(mpi, lambda: assemble_local(s, local, position))
    signs = row_signs(system.rows.diagonal(k=int(part.bounds[comm.getRank()])))
    mat = aij_matrix(row_scaled(system.rows, signs), comm)
    collectively(mpi, lambda: _check_symmetric(mat, system.rows, s.solver.method, mpi))
    gauge = distributed_gauge(local, system.kind, s.bc.anchored[owned], position[local.ids], mpi)
    timings = {"neighbours": t_nl, "assembly": time.perf_counter() - t1}
    return _Distributed(part, owned, system, signs, mat, gauge, timings)


def _solve_floating(d: _Distributed, s: PoissonSetup, solver: SolverOptions, b, u0, callback,
                    dirichlet, mpi):  # fmt: skip
    """The pinned solve(s) of a floating problem; (FloatingSolution, solves, pinned matrix)."""
    gauge, system, PETSc = d.gauge, d.system, petsc()
    pinned = d.matrix.duplicate(copy=True)
    rank = d.matrix.getComm().getRank()
    pinned.zeroRowsColumns((d.part.bounds[rank] + gauge.pins).astype(PETSc.IntType), diag=1.0)
    pin_signs = d.signs.copy()
    pin_signs[gauge.pins] = 1.0
    solves = _PetscSolves(pinned, solver)
    # any Neumann row on a floating component: no closed-form left null vector
    neumann = bool((system.kind[gauge.floating] == ROW_NEUMANN).any())
    y = None if mpi.allreduce(neumann, op=_op("LOR")) else system.left_null
    sol = solve_floating(
        PetscPinned(d.matrix, solves, d.signs, pin_signs, gauge, pinned), gauge, b,
        source_direction(system.kind, system.f_coef), y, s.volume[d.owned], u0, solver.rtol,
        callback, dirichlet=dirichlet,
    )  # fmt: skip
    return sol, solves, pinned


def solve_distributed(setup: PoissonSetup) -> PoissonResult:
    """The petsc backend of :func:`isph.poisson.solve_poisson` (see the module docstring)."""
    comm = petsc().COMM_WORLD
    mpi = comm.tompi4py()
    s = setup
    d = _distribute(s, comm, mpi)
    dirichlet = d.system.kind == ROW_DIRICHLET
    # b / 2^k, exact, when b lies outside [2^-200, 2^200] (see isph.poisson.solve)
    scale = rhs_scale(np.array([mpi.allreduce(float(np.abs(d.system.rhs).max(initial=0.0)),
                                              op=_op("MAX"))]))  # fmt: skip
    b = d.system.rhs / scale
    u0 = np.zeros(d.owned.size) if s.x0 is None else s.x0[d.owned] / scale
    u0[dirichlet] = 0.0  # the homogeneous form
    solver = dataclasses.replace(s.solver, atol=s.solver.atol / scale)
    callback = None
    full = with_dirichlet_values(s.callback, s.bc.dirichlet, s.bc.values[s.bc.dirichlet])
    if full is not None:
        callback = lambda x: full(scale * _in_caller_order(x, d.part, comm))  # noqa: E731
    defect, pinned = None, None
    if d.gauge is None:
        solves = _PetscSolves(d.matrix, solver)
        res = solves.solve(d.signs * np.where(dirichlet, 0.0, b), u0, callback)
        u, iterations, t_solve = res.x, res.iterations, res.timings["solve"]
    else:
        sol, solves, pinned = _solve_floating(d, s, solver, b, u0, callback, dirichlet, mpi)
        u, b, res, iterations = sol.u, sol.rhs, sol.main, sol.iterations
        defect, t_solve = sol.defect, sol.solve_seconds
    u[dirichlet] = b[dirichlet]
    r = d.signs * b - matvec(d.matrix, u)
    if d.gauge is not None:
        r[d.gauge.pins] = 0.0  # the reported pin rows are identity rows holding u
    data = np.where(dirichlet, 0.0, b)  # rtol is relative to the rows with unknowns
    rnorm, bnorm = (float(v) for v in np.sqrt(_sum(mpi)(np.array([r @ r, data @ data]))))
    timings = {**d.timings, "preconditioner": solves.setup_seconds, "solve": t_solve}
    solves.destroy()
    for m in (d.matrix, pinned):
        if m is not None:
            m.destroy()
    fell_back = bool(solves.fallbacks)
    return PoissonResult(
        u=unscaled(_in_caller_order(u, d.part, comm), scale),
        converged=bool(rnorm <= max(solver.rtol * bnorm, solver.atol)),
        iterations=iterations,
        residual_norm=rnorm / bnorm if bnorm > 0 else rnorm * scale,
        residuals=res.residuals,
        timings=timings,
        matrix=None,
        rhs=scale * _in_caller_order(b, d.part, comm),
        method=res.method if fell_back else solver.method,
        preconditioner=res.preconditioner if fell_back else solver.preconditioner,
        kernel=get_kernel(s.kernel).name,
        laplacian=s.laplacian,
        compatibility_defect=defect,
        message=res.message,
        fallbacks=solves.fallbacks,
        dirichlet=s.bc.dirichlet,
        volume=s.volume,
    )


def _in_caller_order(local: np.ndarray, part: Partition, comm: Any) -> np.ndarray:
    """The ranks' rows gathered and put back in the caller's particle order."""
    out = np.empty(part.order.size)
    out[part.order] = allgather(local, comm)
    return out


BACKENDS.add(
    "petsc",
    Backend(
        "petsc", solve=solve_petsc, poisson=solve_distributed, methods=KSP_TYPES,
        preconditioners=PC_TYPES, takes_options=True, takes_operators=True, missing=missing,
    ),
)  # fmt: skip
