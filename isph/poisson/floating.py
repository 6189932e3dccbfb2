"""The pinned solve of a floating (all-Neumann, periodic) Poisson problem.

One algorithm for every backend (see :mod:`isph.poisson.boundary` for the
method): the data are made compatible by a uniform source shift b - lambda c,
the pinned system is solved, and the solution gets a zero volume-weighted
mean.  lambda comes in closed form, (y . b) / (y . c), when the scheme knows
the left null vector y; otherwise from a second pinned solve u_c = A_pin^{-1} c,
lambda = r_b / r_c with r the residual of the pin's own (unpinned) equation,
then u = u_b - lambda u_c, polished by one more solve if that misses rtol.

Dirichlet rows (of components anchored elsewhere in the same system) are
solved in the homogeneous form, as :func:`isph.poisson.problem.solve_on_neighbours`
does: their right-hand side and start values zeroed, their values put back
at the end.

The linear algebra is behind a :class:`PinnedSystem`: isph's CSR matrices in
one process (:class:`CsrPinned`), PETSc's distributed matrices across MPI ranks
(:class:`isph.poisson.distributed.PetscPinned`).  Vectors are the rows this
process holds; every reduction goes through the system or the gauge, so each
rank runs the same steps and sees the same lambda.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from ..errors import SingularSystemError
from .boundary import (
    Gauge,
    compatibility_defect,
    pin_residual,
    pinned_start,
    shifted,
    source_shift,
    zero_mean,
)
from .solvers import SolveResult

__all__ = ["CsrPinned", "FloatingSolution", "PinnedSystem", "solve_floating"]


class PinnedSystem(Protocol):
    """The operations :func:`solve_floating` needs from a backend."""

    def solve(
        self, rhs: np.ndarray, x0: np.ndarray | None, callback: Callable | None
    ) -> SolveResult:
        """Solve A_pin x = rhs (rhs zero at the pins)."""
        ...

    def pin_residual(self, u: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """rhs - A u at the pin of each component, with the unpinned A, shape (count,)."""
        ...

    def pinned_residual_norm(self, u: np.ndarray, rhs: np.ndarray) -> float:
        """||rhs - A_pin u|| over all rows."""
        ...

    def norm(self, v: np.ndarray) -> float:
        """||v|| over all rows."""
        ...


@dataclass
class CsrPinned:
    """:class:`PinnedSystem` of CSR matrices in one process.

    `solve` runs :func:`isph.poisson.solve` on `pinned` (built and timed by the
    caller, possibly reused between time steps).
    """

    matrix: sp.csr_matrix  # the unpinned A
    pinned: sp.csr_matrix  # A_pin: pin rows and columns cleared, 1 on their diagonals
    gauge: Gauge
    solve: Callable[[np.ndarray, np.ndarray | None, Callable | None], SolveResult]

    def pin_residual(self, u: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        return pin_residual(self.gauge, self.matrix, u, rhs)

    def pinned_residual_norm(self, u: np.ndarray, rhs: np.ndarray) -> float:
        return float(np.linalg.norm(rhs - self.pinned @ u))

    def norm(self, v: np.ndarray) -> float:
        return float(np.linalg.norm(v))


@dataclass
class FloatingSolution:
    """What :func:`solve_floating` found.

    Attributes
    ----------
    u : ndarray
        Zero volume-weighted mean on each floating component.
    rhs : ndarray
        The compatible right-hand side b - lambda c, with u's values at the pins
        (the reported system has identity pin rows).
    main : SolveResult
        The first pinned solve (its history is the one reported).
    iterations : int
        All pinned solves together.
    defect : float
        ||lambda c|| / ||b|| over the floating rows.
    auxiliary : ndarray or None
        u_c, when a second solve found lambda (a warm start for the next step).
    solve_seconds : float
    """

    u: np.ndarray
    rhs: np.ndarray
    main: SolveResult
    iterations: int
    defect: float
    auxiliary: np.ndarray | None
    solve_seconds: float


def solve_floating(
    system: PinnedSystem,
    gauge: Gauge,
    b: np.ndarray,
    c: np.ndarray,
    y: np.ndarray | None,
    volume: np.ndarray,
    u0: np.ndarray,
    rtol: float,
    callback: Callable | None = None,
    aux_x0: np.ndarray | None = None,
    dirichlet: np.ndarray | None = None,
) -> FloatingSolution:
    """Gauged solution of the singular system A u = b (see the module docstring).

    Parameters
    ----------
    system : PinnedSystem
    gauge : Gauge
        Floating components and their pins.
    b : ndarray
        The full right-hand side (pins included).
    c : ndarray
        1 on the rows that carry f (:func:`~isph.poisson.boundary.source_direction`).
    y : ndarray or None
        Left null vector when the scheme has it in closed form.
    volume, u0 : ndarray
        Particle volumes (for the mean) and the initial guess.
    rtol : float
        The solves' tolerance (also the polish test).
    callback, aux_x0
        Per-iteration callback of the main solve; warm start of the second.
    dirichlet : ndarray of bool, optional
        The Dirichlet rows (identity rows holding their values in `b`); None: none.

    Raises
    ------
    SingularSystemError
        If a floating component has no row carrying f to absorb the defect.
    """

    dirichlet = np.zeros(b.shape, dtype=bool) if dirichlet is None else dirichlet

    def homogeneous(rhs):
        rhs = rhs.copy()
        rhs[gauge.pins] = 0.0
        rhs[dirichlet] = 0.0
        return rhs

    def pinned_solve(rhs, x0, cb):
        if x0 is not None:
            x0 = x0.copy()
            x0[dirichlet] = 0.0
        return system.solve(homogeneous(rhs), x0, cb)

    lam = source_shift(gauge, y, b, c) if y is not None else None
    aux = None
    main = pinned_solve(
        b if lam is None else shifted(gauge, b, lam, c), pinned_start(gauge, u0), callback
    )
    seconds = main.timings["solve"]
    u, iterations = main.x, main.iterations
    if lam is None:
        x0 = aux_x0 if aux_x0 is not None and aux_x0.shape == b.shape else None
        aux = pinned_solve(c, x0, None)
        seconds += aux.timings["solve"]
        iterations += aux.iterations
        r_c = system.pin_residual(aux.x, c)
        if np.any(r_c == 0.0):
            raise SingularSystemError(
                "a floating component has no row carrying f to absorb the "
                "compatibility defect; add a Dirichlet particle"
            )
        lam = system.pin_residual(u, b) / r_c
        u = u - np.where(gauge.floating, lam[gauge.labels] * aux.x, 0.0)
        # u_b - lambda u_c carries both solves' residuals; polish if that misses rtol
        rhs = homogeneous(shifted(gauge, b, lam, c))
        u[dirichlet] = 0.0
        if system.pinned_residual_norm(u, rhs) > rtol * system.norm(rhs):
            polish = pinned_solve(rhs, u, None)
            seconds += polish.timings["solve"]
            iterations += polish.iterations
            u = polish.x
    defect = compatibility_defect(gauge, b, lam, c)
    b = shifted(gauge, b, lam, c)
    # Report the pinned system with the pin rows as identity rows (no column
    # elimination): its other rows have zero sums, so the zero-mean shift
    # leaves their residuals unchanged, and the pin rows hold the final values.
    u = zero_mean(gauge, u, volume)
    u[dirichlet] = b[dirichlet]  # the Dirichlet values, put back
    b[gauge.pins] = u[gauge.pins]
    return FloatingSolution(u, b, main, iterations, defect, None if aux is None else aux.x, seconds)
