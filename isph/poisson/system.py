"""A Poisson problem set up once and solved for many right-hand sides.

PyAMG's shape (``ml = smoothed_aggregation_solver(A)``, then ``ml.solve(b, x0)``
and ``ml.aspreconditioner()``): :class:`PoissonSystem` owns what depends only on
the particles and the boundary rows (the Laplacian in CSR, the gauge of floating
parts, the pinned matrices, each preconditioner once it is first asked for, the
warm start of a floating problem's second solve), and :meth:`PoissonSystem.solve`
takes ``f`` and a :class:`SolverOptions`.  :func:`poisson_system` builds one from
points; :func:`isph.poisson.solve_poisson` is one set-up and one solve.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError, NeighbourError, particle_list
from ..kernels import DEFAULT_KERNEL, get_kernel
from ..neighbours import NeighbourList
from .backends import BACKENDS
from .boundary import (
    ROW_DIRICHLET,
    BoundaryConditions,
    assemble_rhs,
    assemble_system,
    floating_gauge,
    pinned,
    source_direction,
)
from .defaults import DEFAULT_PRECONDITIONER
from .fallback import ChainedSolves
from .floating import CsrPinned, solve_floating
from .laplacian import DEFAULT_LAPLACIAN, LAPLACIANS
from .options import SolverOptions
from .preconditioners import PRECONDITIONERS
from .result import PoissonResult
from .solvers import SolveResult, safe_norm, solve

__all__ = ["PoissonSystem", "check_rows", "with_dirichlet_values"]


class PoissonSystem:
    """The SPH Poisson problem of one particle set and its boundary rows.

    Parameters
    ----------
    nl : NeighbourList
    volume : ndarray (n,)
    bc : BoundaryConditions
        Row kinds, values, normals and distances (:func:`~isph.poisson.boundary.parse_boundary`).
    laplacian, kernel : str
    density : ndarray (n,), optional
        For the ``variable_density`` Laplacian.

    Attributes
    ----------
    matrix : csr_matrix
        The full system, Dirichlet rows (identity) included.
    gauge : Gauge or None
        The floating components and their pins (None: every part is anchored).
    """

    def __init__(
        self,
        nl: NeighbourList,
        *,
        volume: np.ndarray,
        bc: BoundaryConditions,
        laplacian: str = DEFAULT_LAPLACIAN,
        kernel: str = DEFAULT_KERNEL,
        density: np.ndarray | None = None,
    ) -> None:
        t0 = time.perf_counter()
        self.nl, self.volume, self.bc = nl, volume, bc
        self.scheme, self.kernel = LAPLACIANS.get(laplacian), get_kernel(kernel)
        self.ops = self.scheme.build(nl, volume, density, self.kernel, bc, bool(bc.robin.any()))
        self.matrix, _ = assemble_system(nl, self.ops, bc, np.zeros(nl.n))
        check_rows(self.matrix, bc.kind, nl.h, volume)
        self.gauge = floating_gauge(nl, bc)
        self._pinned = None
        if self.gauge is not None:  # the symmetric pinned form is solved, the other reported
            self._pinned = (pinned(self.matrix, self.gauge.pins, symmetric=True),
                            pinned(self.matrix, self.gauge.pins))  # fmt: skip
        self._built: dict[str, object] = {}
        self._auxiliary: np.ndarray | None = None
        self.setup_seconds = time.perf_counter() - t0

    @property
    def solved_matrix(self) -> sp.csr_matrix:
        """The matrix the Krylov solves see: the system, pinned if it floats."""
        return self.matrix if self._pinned is None else self._pinned[0]

    def preconditioner(self, name: str) -> object:
        """The preconditioner `name` of :attr:`solved_matrix`, built once and kept."""
        if name not in self._built:
            self._built[name] = PRECONDITIONERS.get(name)(self.solved_matrix)
        return self._built[name]

    @property
    def built(self) -> tuple[str, ...]:
        """The names of the preconditioners built so far (a backend that builds its own,
        PETSc, builds none here)."""
        return tuple(self._built)

    def aspreconditioner(self, name: str = DEFAULT_PRECONDITIONER) -> spla.LinearOperator:
        """M^-1 of :attr:`solved_matrix` as a LinearOperator (``rmatvec`` its transpose),
        for scipy's Krylov solvers or any other."""
        M = self.preconditioner(name)
        n = self.solved_matrix.shape[0]
        return spla.LinearOperator((n, n), matvec=M.matvec, rmatvec=M.rmatvec, dtype=float)

    def solve(
        self,
        f: np.ndarray,
        *,
        x0: np.ndarray | None = None,
        options: SolverOptions | None = None,
        callback: Callable[[np.ndarray], None] | None = None,
    ) -> PoissonResult:
        """Solve the system for the right-hand side `f` (n,).

        The Krylov solve runs on the homogeneous form: Dirichlet rows and their
        start values zeroed (the rows are decoupled identity rows, so their unknowns
        stay 0), then u = g is put back; rtol is relative to the data of the rows
        with unknowns (``PoissonResult.residual_norm``).  A floating problem's second
        (gauge) solve starts from the last one's solution.
        """
        t_start = time.perf_counter()
        opts = (options or SolverOptions()).check()
        bc, nl = self.bc, self.nl
        b = assemble_rhs(nl, self.ops, bc, f)
        timings = {"assembly": time.perf_counter() - t_start}
        dirichlet = bc.dirichlet
        u0 = np.zeros(nl.n) if x0 is None else np.array(x0, dtype=np.float64)
        u0[dirichlet] = 0.0  # the homogeneous form
        callback = with_dirichlet_values(callback, dirichlet, bc.values[dirichlet])
        krylov = _Krylov(opts, self)
        A = self.matrix
        defect = aux = None
        if self.gauge is None:
            precond, t_pc = krylov.preconditioner()
            res = krylov.solve(A, np.where(dirichlet, 0.0, b), precond, u0, callback)
            u, iterations = res.x, res.iterations
            timings["preconditioner"] = res.timings["preconditioner"] + t_pc
            timings["solve"] = res.timings["solve"]
        else:
            A_pin, A = self._pinned
            precond, timings["preconditioner"] = krylov.preconditioner()
            y = self.ops.left_null if not bc.neumann[self.gauge.floating].any() else None
            f_coef = self.ops.neumann.f_coef if self.ops.neumann is not None else 0.0
            sol = solve_floating(
                CsrPinned(self.matrix, A_pin, self.gauge,
                          lambda rhs, start, cb: krylov.solve(A_pin, rhs, precond, start, cb)),
                self.gauge, b, source_direction(bc, f_coef), y, self.volume, u0, opts.rtol,
                callback, self._auxiliary, dirichlet,
            )  # fmt: skip
            timings["solve"] = sol.solve_seconds
            u, b, res, iterations = sol.u, sol.rhs, sol.main, sol.iterations
            defect, aux = sol.defect, sol.auxiliary
            if aux is not None:
                self._auxiliary = aux
        u[dirichlet] = bc.values[dirichlet]
        bnorm = safe_norm(b[~dirichlet])  # ||b||^2 must neither overflow nor underflow
        rnorm = safe_norm(b - A @ u)
        timings["total"] = time.perf_counter() - t_start
        return PoissonResult(
            u=u,
            converged=bool(rnorm <= max(opts.rtol * bnorm, opts.atol)),
            iterations=iterations,
            residual_norm=rnorm / bnorm if bnorm > 0 else rnorm,
            residuals=res.residuals,
            timings=timings,
            matrix=A,
            rhs=b,
            method=res.method if krylov.fallbacks else opts.method,
            preconditioner=_name(res.preconditioner if krylov.fallbacks else opts.preconditioner),
            kernel=self.kernel.name,
            laplacian=self.scheme.name,
            compatibility_defect=defect,
            message=res.message,
            fallbacks=krylov.fallbacks,
            dirichlet=dirichlet,
            neighbours=nl,
            volume=self.volume,
            auxiliary=aux,
        )


def with_dirichlet_values(
    callback: Callable[[np.ndarray], None] | None, dirichlet: np.ndarray, values: np.ndarray
) -> Callable[[np.ndarray], None] | None:
    """`callback` fed the iterates of the homogeneous form with the Dirichlet values
    put back (as the caller expects them); `callback` itself if there are none."""
    if callback is None or not dirichlet.any():
        return callback

    def full(xk: np.ndarray) -> None:
        out = xk.copy()
        out[dirichlet] = values
        callback(out)

    return full


def check_rows(A: sp.csr_matrix, kind: np.ndarray, h: np.ndarray, volume: np.ndarray,
               index: np.ndarray | None = None) -> None:  # fmt: skip
    """Refuse systems that no solver can solve, naming the particles.

    * non-finite entries: lengths out of the range of float64 (the Laplacian
      scales like 1/h^2 times volume / h^d);
    * an empty row (after the zeros are dropped): every neighbour in the support
      coincides with the particle (distance 0) or sits where the kernel gradient
      vanishes, so the row is zero and the matrix singular.

    Parameters
    ----------
    A : csr_matrix
        Rows of the assembled system.
    kind, h, volume : ndarray
        Each row's kind and its particle's h and volume.
    index : ndarray, optional
        Each row's particle in the caller's numbering (None: the row number),
        for the petsc pipeline, whose ranks hold a block of rows each.

    Raises
    ------
    InputError
        A non-finite coefficient (naming h and volume).
    NeighbourError
        Empty rows, naming the particles (all in ``error.particles``).
    """
    name = (lambda i: i) if index is None else (lambda i: int(index[i]))
    bad = ~np.isfinite(A.data)
    if bad.any():
        i = int(np.searchsorted(A.indptr, int(np.argmax(bad)), side="right") - 1)
        raise InputError(
            f"h, volume: the equation of particle {name(i)} has a non-finite coefficient "
            f"(h = {h[i]:g}, volume = {volume[i]:g}): lengths of this size overflow "
            "float64; rescale the problem (e.g. to h ~ 1)"
        )
    empty = np.flatnonzero((np.diff(A.indptr) == 0) & (kind != ROW_DIRICHLET))
    if empty.size:
        named = empty if index is None else index[empty]
        raise NeighbourError(
            f"points: the equations of {particle_list(named)} have no non-zero coefficient: "
            "their neighbours coincide with them (distance 0) or sit where the kernel "
            f"gradient vanishes, or the coefficients underflow (h = {h[empty[0]]:g}); "
            "move coincident particles apart or rescale the problem",
            named,
        )


class _Krylov:
    """The solves of one :meth:`PoissonSystem.solve`: plain, or through a fallback chain.

    With a chain, a preconditioner that cannot be built makes the requested solve
    fail like any other link (the chain goes on), and the solves after the first
    start at the link that solved it (:class:`~isph.poisson.fallback.ChainedSolves`).
    ``fallbacks`` collects the links used.  A backend that builds its own
    preconditioners (petsc) gets the preconditioner's name, never a built one.
    """

    def __init__(self, opts: SolverOptions, system: PoissonSystem) -> None:
        self.opts, self.system, self.chain = opts, system, opts.fallback
        self.chained = None if self.chain is None else ChainedSolves(self.chain)
        self.prebuilt = BACKENDS.get(opts.backend).prebuilt_preconditioners

    @property
    def fallbacks(self) -> list[str]:
        return [] if self.chained is None else self.chained.fallbacks

    def preconditioner(self) -> tuple[object, float]:
        """(the system's preconditioner, a deferred build, or the name; set-up seconds)."""
        name = self.opts.preconditioner
        if not self.prebuilt or not isinstance(name, str):  # petsc's own, or a custom one
            return name, 0.0
        if self.chain is not None:
            return _Deferred(self.system, name), 0.0
        t0 = time.perf_counter()
        return self.system.preconditioner(name), time.perf_counter() - t0

    def solve(self, A, b, precond, x0, callback) -> SolveResult:
        settings = self.opts.krylov()
        if self.chain is None:
            return solve(A, b, preconditioner=precond, x0=x0, callback=callback, **settings)
        deferred = isinstance(precond, _Deferred)
        return self.chained.record(self.chain.solve(
            A, b, preconditioner=precond.name if deferred else precond,
            build=precond if deferred else None, x0=x0, callback=callback,
            start=self.chained.start, **settings,
        ))  # fmt: skip


class _Deferred:
    """The system's preconditioner, built when the chain first asks for it."""

    def __init__(self, system: PoissonSystem, name: str) -> None:
        self.system, self.name = system, name

    def __call__(self) -> object:
        return self.system.preconditioner(self.name)


def _name(preconditioner: object) -> str:
    return preconditioner if isinstance(preconditioner, str) else "custom"
