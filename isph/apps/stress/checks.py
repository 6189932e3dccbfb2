"""Independent checks the hard cases share: the true residual and a direct solve."""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from ...poisson import PoissonResult
from ...poisson.solvers import safe_norm

__all__ = ["direct_deviation", "relative", "sound", "true_residual"]


def true_residual(res: PoissonResult) -> float:
    """||rhs - matrix u|| / ||rhs off the Dirichlet rows||, recomputed here (norms of
    power-of-two scaled vectors: the data of a case may be 1e200)."""
    ref = safe_norm(res.rhs[~res.dirichlet])
    return float(safe_norm(res.rhs - res.matrix @ res.u) / ref)


def direct_deviation(res: PoissonResult) -> float:
    """||u - u_LU|| / ||u_LU||, u_LU from SuperLU on the reported system."""
    u = spla.spsolve(res.matrix.tocsc(), res.rhs)
    return float(safe_norm(res.u - u) / safe_norm(u))


def sound(res: PoissonResult, rtol: float) -> bool:
    """Finite u and residual, and converged only with a true residual <= rtol."""
    finite = bool(np.isfinite(res.u).all() and np.isfinite(res.residual_norm))
    return finite and (not res.converged or true_residual(res) <= rtol * (1 + 1e-6))


def relative(u: np.ndarray, reference: np.ndarray) -> float:
    """||u - reference|| / ||reference||."""
    return float(safe_norm(u - reference) / safe_norm(reference))
