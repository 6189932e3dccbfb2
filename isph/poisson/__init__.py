"""The SPH pressure Poisson solver: the central component of isph.

``solve_poisson`` is the entry point; ``assemble_laplacian`` and ``solve`` are
the lower-level stages it strings together.
"""

from . import (
    amg,  # noqa: F401  (registers the "amg" preconditioner, built on preconditioners)
    distributed,  # noqa: F401  (registers the petsc backend)
)
from .backends import BACKENDS
from .laplacian import LAPLACIANS, assemble_laplacian
from .preconditioners import PRECONDITIONERS
from .problem import PoissonResult, solve_poisson
from .solvers import SOLVERS, ConvergenceWarning, SolveResult, solve

__all__ = [
    "BACKENDS",
    "LAPLACIANS",
    "PRECONDITIONERS",
    "SOLVERS",
    "ConvergenceWarning",
    "PoissonResult",
    "SolveResult",
    "assemble_laplacian",
    "solve",
    "solve_poisson",
]
