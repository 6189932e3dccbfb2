"""Gallery problems through the petsc backend on every rank of an MPI run.

    mpiexec -n 2 python tests/mpi_solve.py OUT.npz

Every rank calls ``solve_poisson(..., backend="petsc")`` on the same (all)
particles of each case in ``CASES``; rank 0 writes each solution (in the
caller's particle order), residual, iterations and compatibility defect to
OUT.npz, and whether the other ranks got the same solution.  The last case
has a particle with no neighbour that rank 1 owns: the error must be raised on
every rank (rank 0 records its message and the particles it names), not leave
rank 0 waiting.  A matrix-level ``solve(A, b, backend="petsc")`` of a mixed
system is recorded too, a matrix-free one (an operator that refuses assembly,
``Unassembled``), and a solve through the fallback chain (``FALLBACK``:
the requested solve capped at 2 iterations, so GMRES + ILU takes over).
:mod:`tests.test_petsc` compares the results with the scipy backend.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np
import scipy.sparse as sp

from isph.errors import NeighbourError
from isph.poisson import solve, solve_poisson
from isph.poisson.fallback import DEFAULT_CHAIN
from isph.poisson.gallery import annulus_problem, box_problem, periodic_problem
from isph.poisson.operator import CSROperator

RTOL = 1e-10

#: name -> (problem factory, solver settings): Dirichlet, Neumann (floating),
#: mixed, floating annulus, periodic (closed-form shift)
CASES = {
    "dirichlet": (
        lambda: box_problem(2, 20, disorder="jittered"),
        dict(laplacian="consistent", method="gmres", preconditioner="jacobi"),
    ),
    "neumann": (
        lambda: box_problem(2, 20, disorder="jittered", boundary="neumann"),
        dict(laplacian="consistent", method="bicgstab", preconditioner="ilu"),
    ),
    "mixed": (
        lambda: box_problem(2, 20, disorder="jittered", boundary="mixed"),
        dict(laplacian="brookshaw", method="qmr", preconditioner="amg"),
    ),
    "annulus-neumann-neumann": (
        lambda: annulus_problem(16, outer="neumann"),
        dict(laplacian="consistent", method="qmr", preconditioner="hypre"),
    ),
    "periodic": (
        lambda: periodic_problem(16),
        dict(laplacian="brookshaw", method="cg", preconditioner="ic"),
    ),
}


#: the fallback case: a floating problem whose requested solve cannot converge in maxiter
FALLBACK = (
    lambda: box_problem(2, 16, disorder="jittered", boundary="neumann"),
    dict(laplacian="consistent", method="qmr", preconditioner="jacobi", maxiter=2),
)


class Unassembled(CSROperator):
    """A symmetric matrix as an operator that refuses to be assembled: a backend must
    apply it matrix-free and build its preconditioner from `approximation` (a
    different matrix: A with its off-diagonal entries halved)."""

    def __init__(self, A: sp.csr_array) -> None:
        super().__init__(A, symmetric=True)
        off = sp.csr_array(A - sp.diags_array(A.diagonal()))
        self.approx = sp.csr_array(sp.diags_array(A.diagonal()) + 0.5 * off)

    def tocsr(self):
        raise AssertionError("the operator was assembled")

    def approximation(self) -> sp.csr_array:
        return self.approx


def operator_case():
    """(A, b) of a symmetric SPH system (Brookshaw, Dirichlet, jittered) for the
    operator solve."""
    p = box_problem(2, 16, disorder="jittered")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = solve_poisson(**p.arguments(), maxiter=1)
    return sp.csr_array(system.matrix), system.rhs


def lonely_case():
    """A box problem plus a particle far from the others, at the end of the Morton order."""
    p = box_problem(2, 12)
    far = np.array([[3.0, 3.0]])
    kw = p.arguments()
    kw.update(points=np.concatenate([p.points, far]), f=np.append(p.f, 0.0),
              dirichlet=(np.append(p.dirichlet[0], False), np.append(p.exact, 0.0)))  # fmt: skip
    return kw, p.n


def main(out: str) -> None:
    from petsc4py import PETSc

    mpi = PETSc.COMM_WORLD.tompi4py()
    results = {"ranks": mpi.size}
    for name, (make, settings) in CASES.items():
        p = make()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a solve that misses rtol fails the test
            res = solve_poisson(**p.arguments(), **settings, rtol=RTOL, backend="petsc")
        same = mpi.allreduce(float(np.abs(res.u - mpi.bcast(res.u)).max()), op=_max())
        results.update({
            f"{name}/u": res.u, f"{name}/residual": res.residual_norm,
            f"{name}/iterations": res.iterations, f"{name}/converged": res.converged,
            f"{name}/defect": np.nan if res.compatibility_defect is None
            else res.compatibility_defect, f"{name}/spread": same,
        })  # fmt: skip
    # the matrix-level solve: every rank passes the whole system, PETSc splits its rows
    p = box_problem(2, 16, disorder="jittered", boundary="mixed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = solve_poisson(**p.arguments(), laplacian="consistent", maxiter=1)
    res = solve(system.matrix, system.rhs, method="bicgstab", preconditioner="ilu", rtol=RTOL,
                backend="petsc")  # fmt: skip
    results.update({"matrix/x": res.x, "matrix/converged": res.converged,
                    "matrix/residual": res.residual_norm})  # fmt: skip
    A, b = operator_case()
    res = solve(Unassembled(A), b, method="cg", preconditioner="amg", rtol=RTOL,
                backend="petsc")  # fmt: skip
    results.update({"operator/x": res.x, "operator/converged": res.converged,
                    "operator/residual": res.residual_norm})  # fmt: skip
    make, settings = FALLBACK
    res = solve_poisson(**make().arguments(), **settings, rtol=RTOL, backend="petsc",
                        fallback=DEFAULT_CHAIN)  # fmt: skip
    results.update({"fallback/u": res.u, "fallback/converged": res.converged,
                    "fallback/links": ",".join(res.fallbacks)})  # fmt: skip
    kw, lonely = lonely_case()
    try:
        solve_poisson(**kw, backend="petsc")
        results["lonely"], results["lonely_particles"] = "", np.zeros(0, dtype=int)
    except NeighbourError as exc:
        results["lonely"], results["lonely_particles"] = str(exc), np.array(exc.particles)
    results["lonely_index"] = lonely
    if mpi.rank == 0:
        np.savez(out, **results)


def _max():
    from mpi4py import MPI

    return MPI.MAX


if __name__ == "__main__":
    main(sys.argv[1])
