"""The PETSc backend of the Krylov solve, through petsc4py (``pip install "isph[petsc]"``).

isph's names map to PETSc's (:data:`KSP_TYPES`, :data:`PC_TYPES`):

========== ========== ===== =====================================================
method     KSP type   side  note
========== ========== ===== =====================================================
qmr        tfqmr      right transpose-free QMR [1]_ (isph's qmr is Freund-Nachtigal)
cg         cg         left  symmetric A only
gmres      gmres      right restart 30, or ``restart``
bicg       bicg       left
cgs        cgs        right
bicgstab   bcgs       right
========== ========== ===== =====================================================

preconditioners: none, jacobi, ilu (ILU(0); block Jacobi with ILU(0) blocks on
several ranks), ic -> icc (likewise, with a positive-definite shift), amg ->
gamg (smoothed aggregation), hypre -> BoomerAMG [2]_ (when PETSc was built with
hypre; it has no transpose, so not with bicg).  ``options`` go to PETSc's
options database under a prefix of their own, after these defaults, so they
override them (``{"ksp_type": "fgmres"}``,
``{"pc_hypre_boomeramg_strong_threshold": 0.5}``), except the tolerances and
the iteration cap, which are the ``rtol``, ``atol`` and ``maxiter`` arguments.

Stopping test: the true residual, ``||b - A x|| <= max(rtol ||b||, atol)``,
as in :func:`isph.poisson.solve`: every method runs with
``KSPSetNormType(UNPRECONDITIONED)`` on the side where PETSc supports it
(the table; measured with petsc4py 3.18), PETSc's default test then compares
that norm with rtol ||b||.  TFQMR's norm is an estimate of the residual, so
the true residual is checked after the solve and the solve continues from its
iterate (at most ``MAX_RESTARTS`` times) when the estimate met the tolerance
and the residual did not.

isph systems hold Laplacian rows (negative diagonal) and Dirichlet rows
(+1).  PETSc's ICC, GAMG, BoomerAMG and CG expect a positive diagonal, so
the rows are multiplied by S = sign(diag A) (1 where the diagonal is 0) before
PETSc sees them: S b - S A x has the norm of b - A x, so the solve and its
reports are those of the caller's system.

References
----------
.. [1] R. W. Freund, "A transpose-free quasi-minimal residual algorithm for
   non-Hermitian linear systems", SIAM J. Sci. Comput. 14 (1993) 470-482.
.. [2] V. E. Henson, U. M. Yang, "BoomerAMG: a parallel algebraic multigrid
   solver and preconditioner", Appl. Numer. Math. 41 (2002) 155-177.
.. [3] S. Balay et al., *PETSc/TAO Users Manual*, ANL-21/39 rev. 3.18 (2022).
"""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..config import one_blas_thread
from ..errors import BackendUnavailableError, InputError
from ..registry import Registry
from .krylov import STAGNATED, StagnationTest
from .operator import Operator
from .options import SolverOptions
from .partition import block_bounds
from .solvers import MAX_RESTARTS, SolveResult, convergence_message, default_maxiter
from .symmetry import is_symmetric

__all__ = [
    "KSP_TYPES",
    "PC_TYPES",
    "KrylovType",
    "PetscKrylov",
    "PetscPreconditioner",
    "aij_matrix",
    "allgather",
    "missing",
    "petsc",
    "row_scaled",
    "row_signs",
    "solve_petsc",
]

INSTALL = 'pip install "isph[petsc]" with PETSc installed (see docs/petsc.md)'


def missing() -> str:
    """What the petsc backend lacks here ("" when petsc4py and mpi4py are installed)."""
    for module in ("petsc4py", "mpi4py"):
        if importlib.util.find_spec(module) is None:
            return f"{module} is not installed; {INSTALL}"
    return ""


def petsc() -> Any:
    """petsc4py's ``PETSc`` module, imported on first use (the package is optional)."""
    try:
        from petsc4py import PETSc
    except ImportError as exc:
        raise BackendUnavailableError(f"backend='petsc' cannot run here: {exc}; {INSTALL}") from exc
    return PETSc


# --- names ---------------------------------------------------------------------


@dataclass(frozen=True)
class KrylovType:
    """A PETSc KSP type and the preconditioner side on which it reports the true residual."""

    ksp: str
    side: str  # "left" or "right"
    options: tuple[str, ...] = ()  # isph keywords it takes (``restart``)
    symmetric_only: bool = False
    transpose: bool = False  # applies the transposed preconditioner

    def settings(self, restart: int | None) -> dict[str, object]:
        """PETSc options for this method."""
        out: dict[str, object] = {
            "ksp_type": self.ksp,
            "ksp_pc_side": self.side,
            "ksp_norm_type": "unpreconditioned",
        }
        if restart is not None:
            out[f"ksp_{self.ksp}_restart"] = int(restart)
        return out


KSP_TYPES: Registry[KrylovType] = Registry("PETSc solver", argument="method")
KSP_TYPES.add("qmr", KrylovType("tfqmr", "right"))
KSP_TYPES.add("cg", KrylovType("cg", "left", symmetric_only=True))
KSP_TYPES.add("gmres", KrylovType("gmres", "right", ("restart",)))
KSP_TYPES.add("bicg", KrylovType("bicg", "left", transpose=True))
KSP_TYPES.add("cgs", KrylovType("cgs", "right"))
KSP_TYPES.add("bicgstab", KrylovType("bcgs", "right"))


@dataclass(frozen=True)
class PetscPreconditioner:
    """PETSc options that build a PC on one rank (`serial`) and on several (`parallel`)."""

    serial: Mapping[str, object]
    parallel: Mapping[str, object] | None = None  # None: as on one rank
    package: str | None = None  # an external package PETSc must have been built with
    transpose: bool = True  # PETSc applies its transpose (BiCG needs it)

    def settings(self, ranks: int) -> dict[str, object]:
        """PETSc options for `ranks` processes."""
        if self.package is not None and not petsc().Sys.hasExternalPackage(self.package):
            raise BackendUnavailableError(
                f"this PETSc was built without {self.package}; choose another preconditioner"
            )
        return dict(self.serial if ranks == 1 or self.parallel is None else self.parallel)


def _factored(kind: str, **extra: object) -> PetscPreconditioner:
    """An incomplete factorisation: sequential in PETSc, so block Jacobi across ranks."""
    sub = {f"sub_{k}": v for k, v in extra.items()}
    return PetscPreconditioner({"pc_type": kind, **extra}, {"pc_type": "bjacobi",
                               "sub_pc_type": kind, **sub})  # fmt: skip


PC_TYPES: Registry[PetscPreconditioner] = Registry("PETSc preconditioner", "preconditioner")
PC_TYPES.add("none", PetscPreconditioner({"pc_type": "none"}))
PC_TYPES.add("jacobi", PetscPreconditioner({"pc_type": "jacobi"}))
PC_TYPES.add("ilu", _factored("ilu"))
PC_TYPES.add("ic", _factored("icc", pc_factor_shift_type="positive_definite"))
PC_TYPES.add("amg", PetscPreconditioner({"pc_type": "gamg"}))
PC_TYPES.add(
    "hypre",
    PetscPreconditioner(
        {"pc_type": "hypre", "pc_hypre_type": "boomeramg"}, package="hypre", transpose=False
    ),
)

_PREFIXES = itertools.count()
#: PETSc options that the solve's own arguments set (the stopping test is isph's)
_OWN_OPTIONS = {"ksp_rtol": "rtol", "ksp_atol": "atol", "ksp_max_it": "maxiter"}


@contextlib.contextmanager
def _options(prefix: str, values: Mapping[str, object]) -> Iterator[None]:
    """`values` in PETSc's options database under `prefix`, for the block's duration."""
    db = petsc().Options()
    keys = [prefix + k.lstrip("-") for k in values]
    for key, value in zip(keys, values.values(), strict=True):
        db[key] = "" if value is None else str(value).lower() if isinstance(value, bool) else value
    try:
        yield
    finally:
        for key in keys:
            db.delValue(key)


# --- distributed vectors and matrices ----------------------------------------


def row_signs(diagonal: np.ndarray) -> np.ndarray:
    """S = sign(diag A), 1 where the diagonal is 0 (see the module docstring)."""
    return np.where(np.asarray(diagonal) < 0.0, -1.0, 1.0)


def row_scaled(rows: sp.csr_matrix, signs: np.ndarray) -> sp.csr_matrix:
    """diag(signs) rows, without a sparse product."""
    out = sp.csr_matrix(rows, copy=True)
    out.data *= np.repeat(signs, np.diff(out.indptr))
    return out


def aij_matrix(rows: sp.csr_matrix, comm: Any) -> Any:
    """A PETSc AIJ matrix from this rank's rows (CSR, global sorted columns).

    The row blocks of the ranks follow rank order and the columns are split
    like the rows (a square system).
    """
    PETSc = petsc()
    m, n = rows.shape
    it = PETSc.IntType
    return PETSc.Mat().createAIJ(
        size=((m, n), (m, n)),
        csr=(
            rows.indptr.astype(it, copy=False),
            rows.indices.astype(it, copy=False),
            np.asarray(rows.data, np.float64),
        ),
        comm=comm,
    )


class _ShellProduct:
    """The context of a PETSc shell matrix: this rank's rows of diag(signs) A x.

    Every rank holds the whole operator (the ranks pass the same A), so a product
    gathers x, applies A to it and keeps this rank's rows: the method is the
    isph backend's, its products are not spread over the ranks.
    """

    def __init__(self, op: Operator, signs: np.ndarray, lo: int, hi: int) -> None:
        self.op, self.signs, self.lo, self.hi = op, signs, lo, hi
        self.out = np.empty(op.shape[0])

    def mult(self, mat: Any, x: Any, y: Any) -> None:
        self.op.matvec_into(allgather(x.getArray(readonly=True), x.getComm()), self.out)
        y.setArray(self.signs * self.out[self.lo : self.hi])

    def multTranspose(self, mat: Any, x: Any, y: Any) -> None:
        # (S A)^T x = A^T (S x): scale the gathered input, not the output
        full = allgather(self.signs * x.getArray(readonly=True), x.getComm())
        self.op.rmatvec_into(full, self.out)
        y.setArray(self.out[self.lo : self.hi])


def _canonical(A: sp.sparray | sp.spmatrix) -> sp.csr_matrix:
    """A as CSR with sorted columns (what :func:`aij_matrix` takes)."""
    out = sp.csr_matrix(A)
    if not out.has_sorted_indices:
        out = out.sorted_indices()
    return out


def shell_matrix(op: Operator, signs: np.ndarray, lo: int, hi: int, comm: Any) -> Any:
    """A PETSc shell matrix applying rows lo:hi of diag(signs) `op` (matrix-free).

    PETSc builds the preconditioner from the matrix passed beside it (the
    operator's ``approximation()``), as the isph backend does.
    """
    PETSc = petsc()
    n = op.shape[0]
    mat = PETSc.Mat().createPython(((hi - lo, n), (hi - lo, n)),
                                   context=_ShellProduct(op, signs, lo, hi), comm=comm)  # fmt: skip
    mat.setUp()
    return mat


def allgather(local: np.ndarray, comm: Any) -> np.ndarray:
    """The ranks' `local` arrays concatenated in rank order, on every rank."""
    mpi = comm.tompi4py()
    local = np.ascontiguousarray(local, dtype=np.float64)
    counts = mpi.allgather(local.size)
    out = np.empty(sum(counts))
    mpi.Allgatherv(local, [out, counts])
    return out


def _vector(mat: Any, values: np.ndarray | None) -> Any:
    v = mat.createVecRight()
    if values is None:
        v.set(0.0)
    else:
        v.setArray(np.asarray(values, dtype=np.float64))
    return v


def matvec(mat: Any, u: np.ndarray) -> np.ndarray:
    """This rank's rows of A u, for this rank's part of u."""
    x, y = _vector(mat, u), mat.createVecLeft()
    mat.mult(x, y)
    out = y.getArray().copy()
    x.destroy()
    y.destroy()
    return out


def _per_iteration(logged: np.ndarray, iterations: int, start: float) -> np.ndarray:
    """PETSc's residual log as ``iterations + 1`` entries, the initial residual first.

    Most methods log once per iteration; TFQMR logs at both half-steps (and
    may stop at the first), so its log is sampled evenly down to one entry per
    iteration, ending at the last one logged.
    """
    if logged.size == 0:
        return np.full(iterations + 1, start)
    return logged[np.rint(np.linspace(0, logged.size - 1, iterations + 1)).astype(np.int64)]


def _reason_names() -> dict[int, str]:
    reasons = petsc().KSP.ConvergedReason
    return {v: k for k, v in vars(reasons).items() if k.isupper() and isinstance(v, int)}


# --- the solve -----------------------------------------------------------------


@dataclass
class PetscKrylov:
    """A KSP on one PETSc matrix, set up once (the preconditioner) and solved many times.

    Parameters
    ----------
    matrix : petsc4py.PETSc.Mat
        The (row-scaled) system; its communicator is the KSP's.  A shell matrix
        (:func:`shell_matrix`) needs `pmat`.
    settings : SolverOptions
        Its method and preconditioner names in :data:`KSP_TYPES`, :data:`PC_TYPES`;
        rtol, atol, maxiter, restart and the PETSc options as in
        :func:`isph.poisson.solve`; ``stagnation``, the window of isph's stagnation
        test (:class:`~isph.poisson.krylov.StagnationTest`), run as the KSP's
        convergence test (None: PETSc's default test).
    pmat : petsc4py.PETSc.Mat, optional
        The assembled matrix the preconditioner is built from (default `matrix`).
    """

    matrix: Any
    settings: SolverOptions
    pmat: Any = None
    setup_seconds: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        PETSc = petsc()
        comm = self.matrix.getComm()
        n = self.matrix.getSize()[0]
        s = self.settings
        self.method, self.preconditioner = s.method, s.preconditioner
        self.rtol, self.atol, self.stagnation = s.rtol, s.atol, s.stagnation
        self.maxiter = s.maxiter or default_maxiter(n)
        user = {k.lstrip("-"): v for k, v in (s.options or {}).items()}
        taken = sorted(set(user) & set(_OWN_OPTIONS))
        if taken:
            raise InputError(
                f"options: {taken[0]!r} is set by the argument {_OWN_OPTIONS[taken[0]]!r}; "
                "pass that instead"
            )
        self.kind = KSP_TYPES.get(self.method)
        if self.kind.transpose and not PC_TYPES.get(self.preconditioner).transpose:
            # measured: PETSc 3.18's BiCG with BoomerAMG returns NaN at once
            raise InputError(
                f"method={self.method!r} applies the transposed preconditioner, which "
                f"preconditioner={self.preconditioner!r} lacks in PETSc; use method='bicgstab'"
            )
        values = {
            **self.kind.settings(s.restart),
            **PC_TYPES.get(self.preconditioner).settings(comm.getSize()),
            **user,
        }
        self.ksp = PETSc.KSP().create(comm)
        prefix = f"isph{next(_PREFIXES)}_"
        self.ksp.setOptionsPrefix(prefix)
        self.ksp.setOperators(self.matrix, self.matrix if self.pmat is None else self.pmat)
        self.ksp.setTolerances(rtol=self.rtol, atol=self.atol, max_it=self.maxiter)
        self.ksp.setConvergenceHistory(length=self.maxiter + 1, reset=True)
        t0 = time.perf_counter()
        with _options(prefix, values), one_blas_thread():
            self.ksp.setFromOptions()  # sub-solvers (bjacobi blocks, AMG levels) read
            self.ksp.setUp()  # their options while the preconditioner is built
        self.setup_seconds = time.perf_counter() - t0
        self.names = _reason_names()

    def solve(
        self, b: np.ndarray, x0: np.ndarray | None = None, callback: Callable | None = None
    ) -> SolveResult:
        """Solve with this rank's rows of b (and x0); the result's x is this rank's rows.

        PETSc solves for the correction d in A d = b - A x from a zero guess and
        x += d: with right preconditioning, PETSc 3.18's TFQMR applies M^{-1} to
        a nonzero initial guess along with its correction (measured: the true
        residual stalled at 2e-5 with GAMG), so no KSP is given one.  The test
        ``||b - A x|| <= max(rtol ||b||, atol)`` is passed to PETSc as an
        absolute tolerance, since its relative one refers to the correction's
        right-hand side.  `callback(x_local)` runs once per iteration (it builds
        the iterate, a cost PETSc's methods otherwise avoid).
        """
        ksp, mat = self.ksp, self.matrix
        bv, r, d = mat.createVecLeft(), mat.createVecLeft(), mat.createVecRight()
        bv.setArray(np.asarray(b, dtype=np.float64))
        x = np.zeros(bv.getLocalSize()) if x0 is None else np.array(x0, dtype=np.float64)
        bnorm = bv.norm()
        tol = max(self.rtol * bnorm, self.atol)
        scale = bnorm if bnorm > 0 else 1.0  # residuals relative to ||b|| (absolute if b = 0)
        ksp.setInitialGuessNonzero(False)
        if callback is not None:

            def monitor(k, its, rnorm):
                if its > 0:  # PETSc also calls it before the first iteration
                    callback(x + k.buildSolution().getArray())

            ksp.setMonitor(monitor)
        history = np.zeros(0)
        iterations, seconds = 0, 0.0
        stagnated = self._stagnation_test(tol, lambda: iterations)
        for _ in range(MAX_RESTARTS + 1):
            r.setArray(np.asarray(b, dtype=np.float64) - matvec(mat, x))
            start = r.norm()
            ksp.setTolerances(rtol=0.0, atol=tol, max_it=self.maxiter - iterations)
            t0 = time.perf_counter()
            with one_blas_thread():
                ksp.solve(r, d)
            seconds += time.perf_counter() - t0
            its = ksp.getIterationNumber()
            iterations += its
            # a restart's first entry is the true residual it starts from
            logged = _per_iteration(ksp.getConvergenceHistory(), its, start)
            history = np.concatenate([history[:-1], logged / scale])
            x += d.getArray()
            rnorm = self.norm(np.asarray(b) - matvec(mat, x))
            reason = ksp.getConvergedReason()
            if rnorm <= tol or reason <= 0 or iterations >= self.maxiter:
                break  # else PETSc's norm met the tolerance and the true residual did not
        ksp.cancelMonitor()
        converged = bool(rnorm <= tol)
        for v in (bv, r, d):
            v.destroy()
        message = (
            convergence_message(STAGNATED, iterations, rnorm / scale, converged)
            if stagnated[0] and not converged
            else self._message(reason, iterations, rnorm / scale, converged)
        )
        return SolveResult(
            x, converged, iterations, rnorm / scale, history, self.method, self.preconditioner,
            message, {"preconditioner": self.setup_seconds, "solve": seconds},
        )  # fmt: skip

    def _stagnation_test(self, tol: float, done: Callable[[], int]) -> list[bool]:
        """Install isph's stagnation test as the KSP's convergence test, if asked.

        PETSc's default test cannot be called from Python in petsc4py 3.18, so
        this one does its work for the settings used here (rtol = 0, atol =
        `tol` on the true residual): converged at ``rnorm <= tol``, diverged on
        NaN or beyond dtol times the first residual, then the stagnation test
        once per iteration (TFQMR tests at both half-steps).  `done()` is the
        iterations of the earlier restarts.  Returns a flag list, ``[True]``
        once the test stopped the solve.
        """
        flag = [False]
        if self.stagnation is None:
            return flag
        reasons = petsc().KSP.ConvergedReason
        test = StagnationTest(self.stagnation, tol, self.maxiter)
        divtol = self.ksp.getTolerances()[2]
        seen = {"first": None, "its": 0}

        def converged(ksp, its, rnorm):
            if not math.isfinite(rnorm):
                return reasons.DIVERGED_NANORINF
            if its == 0 or seen["first"] is None:
                seen["first"], seen["its"] = rnorm, its
            if rnorm <= tol:
                return reasons.CONVERGED_ATOL
            if its > 0 and rnorm >= divtol * seen["first"]:
                return reasons.DIVERGED_DTOL
            if its > seen["its"]:
                seen["its"] = its
                if test(done() + its, rnorm):
                    flag[0] = True
                    return reasons.DIVERGED_BREAKDOWN
            return reasons.ITERATING

        self.ksp.setConvergenceTest(converged)
        return flag

    def norm(self, v: np.ndarray) -> float:
        """||v|| over the ranks, for this rank's part of v."""
        w = _vector(self.matrix, v)
        out = w.norm()
        w.destroy()
        return out

    def _message(self, reason: int, iterations: int, residual: float, converged: bool) -> str:
        name = self.names.get(reason, str(reason))
        if converged:
            return f"converged in {iterations} iterations (relative residual {residual:.3e})"
        return (
            f"not converged after {iterations} iterations (relative residual "
            f"{residual:.3e}; PETSc {self.ksp.getType()}: {name})"
        )

    def destroy(self) -> None:
        """Free the KSP and its preconditioner (not the matrix)."""
        self.ksp.destroy()


def solve_petsc(
    A: sp.csr_array | Operator,
    b: np.ndarray,
    settings: SolverOptions,
    *,
    x0: np.ndarray | None,
    callback: Callable[[np.ndarray], object] | None = None,
    prebuilt: None = None,
) -> SolveResult:
    """The petsc backend of :func:`isph.poisson.solve` (arguments checked there; PETSc
    builds its preconditioner from ``settings.preconditioner``, it takes no prebuilt
    one).

    Every rank passes the same A and b; rank r hands PETSc its block of rows
    (:func:`block_bounds`), and every rank gets the whole x.  An
    :class:`~isph.poisson.operator.Operator` A is applied without a matrix (a
    shell, :func:`shell_matrix`) and PETSc builds the preconditioner from its
    ``approximation()`` (the projection's compact Laplacian S), the method of the
    isph backend.
    """
    PETSc = petsc()
    comm = PETSc.COMM_WORLD
    kind = KSP_TYPES.get(settings.method)
    free = isinstance(A, Operator)
    if kind.symmetric_only and not (A.symmetric if free else is_symmetric(A)):
        raise InputError(
            f"method={settings.method!r} needs a symmetric matrix and A is not symmetric; "
            "use method='qmr', 'gmres' or 'bicgstab'"
        )
    lo, hi = block_bounds(A.shape[0], comm.getSize())[comm.getRank() : comm.getRank() + 2]
    signs = row_signs(A.diagonal())
    s = signs[lo:hi]
    if free:
        mat = shell_matrix(A, s, lo, hi, comm)
        pmat = aij_matrix(row_scaled(_canonical(A.approximation())[lo:hi], s), comm)
    else:
        mat = aij_matrix(row_scaled(A[lo:hi], s), comm)  # A is canonical: sorted columns
        pmat = None
    krylov = PetscKrylov(mat, settings, pmat)
    local = None if callback is None else (lambda x: callback(allgather(x, comm)))
    res = krylov.solve(s * b[lo:hi], None if x0 is None else x0[lo:hi], local)
    krylov.destroy()
    for m in (mat, pmat):
        if m is not None:
            m.destroy()
    res.x = allgather(res.x, comm)
    return res
