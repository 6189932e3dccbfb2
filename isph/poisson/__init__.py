"""The SPH pressure Poisson solver: the central component of isph.

``solve_poisson`` is the entry point; ``poisson_system`` sets a problem up once
for many right-hand sides (``PoissonSystem.solve``, ``SolverOptions``);
``assemble_laplacian`` and ``solve`` are the lower-level stages.
"""

from . import (
    amg,  # noqa: F401  (registers the "amg" preconditioner, built on preconditioners)
    distributed,  # noqa: F401  (registers the petsc backend)
)
from .backends import BACKENDS
from .laplacian import LAPLACIANS, assemble_laplacian
from .options import SolverOptions
from .preconditioners import PRECONDITIONERS
from .problem import poisson_system, solve_poisson
from .result import PoissonResult
from .solvers import SOLVERS, ConvergenceWarning, SolveResult, solve
from .system import PoissonSystem

__all__ = [
    "BACKENDS",
    "LAPLACIANS",
    "PRECONDITIONERS",
    "SOLVERS",
    "ConvergenceWarning",
    "PoissonResult",
    "PoissonSystem",
    "SolveResult",
    "SolverOptions",
    "assemble_laplacian",
    "poisson_system",
    "solve",
    "solve_poisson",
]
