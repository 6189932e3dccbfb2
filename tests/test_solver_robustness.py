"""Fixes the stress suite found in the Krylov solvers, each against a known answer."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pyamg.gallery import poisson

from isph.apps.stress.breakdown_cases import cyclic_shift, lanczos_breakdown_system
from isph.poisson.krylov import STAGNATED
from isph.poisson.solvers import SOLVERS, ConvergenceWarning, safe_norm, solve

RTOL = 1e-8


def _quiet(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return solve(**kw)


@pytest.mark.parametrize("method", ["qmr", "bicg"])
def test_near_breakdown_is_a_breakdown(method: str) -> None:
    """b^T A b = 0 to round-off (not exactly): the first Lanczos scalar is below its own
    round-off.  Before: QMR ran to maxiter at residual 1, BiCG returned residual 5e39."""
    A, b = lanczos_breakdown_system()
    assert 0 < abs(b @ (A @ b)) <= 1e-12 * np.linalg.norm(b) * np.linalg.norm(A @ b)
    _, info, history = SOLVERS.get(method)(A, b, rtol=RTOL)
    assert info == -1 and len(history) == 1
    res = _quiet(A=A, b=b, method=method, preconditioner="none")
    assert "breakdown after 0 iterations" in res.message


@pytest.mark.parametrize("method", [m for m in SOLVERS.names() if m != "cg"])  # A: non-symmetric
def test_unconverged_result_is_never_worse_than_the_start(method: str) -> None:
    """Whatever a method does on the breakdown system, x is no worse than x0 = 0."""
    A, b = lanczos_breakdown_system()
    res = _quiet(A=A, b=b, method=method, preconditioner="none", maxiter=300)
    assert np.isfinite(res.x).all()
    assert res.residual_norm <= 1.0 + 1e-12
    assert res.residuals[-1] == pytest.approx(res.residual_norm, rel=1e-9)


def test_stagnation_stops_a_solve_that_cannot_converge() -> None:
    n, window = 400, 50
    S, e = cyclic_shift(n), np.eye(n)[0]
    full = _quiet(A=S, b=e, method="gmres", preconditioner="none")
    assert full.iterations == 10 * n and not full.converged  # no progress until maxiter
    cut = _quiet(A=S, b=e, method="gmres", preconditioner="none", stagnation=window)
    assert not cut.converged and window < cut.iterations <= 2 * window
    assert "stagnated" in cut.message
    _, info, _ = SOLVERS.get("gmres")(S, e, stagnation=window)
    assert info == STAGNATED


@pytest.mark.parametrize("method", SOLVERS.names())
def test_stagnation_test_leaves_converging_solves_alone(method: str) -> None:
    A = sp.csr_array(poisson((30, 30), format="csr"))
    b = np.random.default_rng(0).standard_normal(900)
    plain = solve(A, b, method=method, preconditioner="jacobi", rtol=RTOL)
    watched = solve(A, b, method=method, preconditioner="jacobi", rtol=RTOL, stagnation=20)
    assert plain.converged and watched.converged
    assert watched.iterations == plain.iterations
    np.testing.assert_array_equal(watched.x, plain.x)


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e200, 1e300])
@pytest.mark.parametrize("method", ["qmr", "gmres", "bicgstab"])
def test_extreme_right_hand_sides(method: str, scale: float) -> None:
    """||b||^2 overflowed (every x 'converged', residual NaN) or underflowed (x = 0
    returned for b != 0); now the solution scales with b."""
    A = sp.csr_array(poisson((16, 16), format="csr"))
    b = np.random.default_rng(1).standard_normal(256)
    res = solve(A, b * scale, method=method, rtol=RTOL)
    assert res.converged and math.isfinite(res.residual_norm) and res.residual_norm <= RTOL
    exact = spla.spsolve(A.tocsc(), b)
    assert np.linalg.norm(res.x / scale - exact) <= 1e-5 * np.linalg.norm(exact)


@pytest.mark.parametrize("scale", [2.0**-700, 2.0**700])
def test_extreme_matrix_entries(scale: float) -> None:
    """A ~ 1e-211 or 1e211: the Lanczos scalars of the unscaled system underflow."""
    A = sp.csr_array(poisson((16, 16), format="csr"))
    b = np.random.default_rng(2).standard_normal(256)
    ref = solve(A, b, rtol=RTOL)
    res = solve(A * scale, b, rtol=RTOL)
    assert res.converged and res.iterations == ref.iterations
    np.testing.assert_allclose(res.x * scale, ref.x, rtol=1e-12)


def test_safe_norm() -> None:
    v = np.array([3.0, 4.0])
    for s in (1.0, 1e-300, 1e300, 2.0**-1070):
        assert safe_norm(v * s) == pytest.approx(5.0 * s, rel=1e-15)
    assert safe_norm(np.zeros(3)) == 0.0
