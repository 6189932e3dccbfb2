"""What a Poisson solve returns: :class:`PoissonResult`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..neighbours import NeighbourList
from ..operators import gradient
from .laplacian import LAPLACIANS

__all__ = ["PoissonResult"]


@dataclass
class PoissonResult:
    """Solution of an SPH Poisson problem and what it cost.

    Attributes
    ----------
    u : ndarray (n,)
        The solution (zero volume-weighted mean on floating components).
    converged : bool
        True only if ``residual_norm <= rtol`` (or the absolute residual meets atol).
    iterations : int
        Krylov iterations spent: the main solve, plus on floating problems
        without a closed-form source shift the second solve and any polish.
    residual_norm : float
        ``norm(rhs - matrix @ u) / norm(rhs[~dirichlet])``, recomputed after the
        solve.  The Dirichlet rows (u_i = g_i, exactly satisfied) are left out
        of the reference: their values carry the units of u, the other rows
        those of Lap u, so with them a domain of size 1e10 "converged" at the
        initial guess (its rows' data were 1e-20 of the Dirichlet values).
    residuals : ndarray
        Relative residual history of the main solve.
    timings : dict
        Seconds spent in ``neighbours``, ``assembly``, ``preconditioner``,
        ``solve`` and the ``total``.
    matrix : scipy.sparse.csr_matrix (n, n) or None
        The full system solved, Dirichlet rows (identity) included.  None from
        the petsc backend's pipeline, whose matrix lives spread over the ranks.
    rhs : ndarray (n,)
        Its right-hand side (Dirichlet columns eliminated, the incompatible
        part of a floating problem removed).  On floating problems the system
        is the pinned one: one identity row per floating component, holding
        the solution's value there (see :mod:`isph.poisson.boundary`).
    compatibility_defect : float or None
        For singular (floating) problems, ||lambda c|| / ||b||: the share of the
        data removed as a uniform source shift to make it compatible; None when
        every particle is anchored by a Dirichlet or Robin row.
    dirichlet : ndarray (n,) of bool
        The Dirichlet rows (left out of the residual's reference).
    fallbacks : list of str
        The fallback links a solve needed (``fallback=`` chain), in order; empty
        when the requested method and preconditioner converged.
    """

    u: np.ndarray
    converged: bool
    iterations: int
    residual_norm: float
    residuals: np.ndarray
    timings: dict[str, float]
    matrix: sp.csr_matrix | None
    rhs: np.ndarray
    method: str
    preconditioner: str
    kernel: str
    laplacian: str
    compatibility_defect: float | None = None
    message: str = ""
    fallbacks: list[str] = field(default_factory=list)
    dirichlet: np.ndarray | None = field(default=None, repr=False)  # mask of the Dirichlet rows
    neighbours: NeighbourList | None = field(default=None, repr=False)
    volume: np.ndarray | None = field(default=None, repr=False)
    auxiliary: np.ndarray | None = field(default=None, repr=False)  # gauge solve, for warm starts
    rtol: float | None = None  # the tolerance solved to (rtol="auto" resolved)

    def gradient(self) -> np.ndarray:
        """Gradient of u, shape (n, d) (e.g. E = -grad phi), with the Laplacian's own
        consistency: the Bonet-Lok corrected SPH gradient for the radial schemes,
        the quadratic least-squares gradient for ``consistent``."""
        if self.neighbours is None or self.volume is None:
            raise InputError("this result holds no neighbour list to take a gradient on")
        w = LAPLACIANS.get(self.laplacian).gradient(self.neighbours, self.volume, self.kernel)
        return gradient(self.neighbours, w, self.u)
