"""The fallback chain: each link forced to fail in turn, checked against a direct solve."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from isph.apps.stress.breakdown_cases import convection_diffusion, lanczos_breakdown_system
from isph.errors import InputError, SingularSystemError, UnknownNameError
from isph.poisson import solve_poisson
from isph.poisson.fallback import (
    DEFAULT_CHAIN,
    DirectLink,
    FallbackChain,
    KrylovLink,
)
from isph.poisson.gallery import box_problem
from isph.poisson.solvers import ConvergenceWarning

RTOL = 1e-8


@pytest.fixture(scope="module")
def breakdown():
    A, b = lanczos_breakdown_system(12)
    return A, b, spla.spsolve(A.tocsc(), b)


def _rel(x, y) -> float:
    return float(np.linalg.norm(x - y) / np.linalg.norm(y))


def test_requested_solve_kept_when_it_converges() -> None:
    A = convection_diffusion(12)
    b = np.ones(A.shape[0])
    res = DEFAULT_CHAIN.solve(A, b, rtol=RTOL)
    assert res.converged and res.fallbacks == [] and res.method == "qmr"
    assert _rel(res.x, spla.spsolve(A.tocsc(), b)) <= 1e-6


@pytest.mark.parametrize("method", ["qmr", "bicg"])
def test_requested_fails_then_gmres_ilu(breakdown, method: str) -> None:
    A, b, exact = breakdown
    res = DEFAULT_CHAIN.solve(A, b, method=method, preconditioner="none", rtol=RTOL)
    assert res.converged and res.fallbacks == ["gmres+ilu"]
    assert (res.method, res.preconditioner) == ("gmres", "ilu")
    assert f"{method}+none: breakdown" in res.message and "fell back to gmres+ilu" in res.message
    assert _rel(res.x, exact) <= 1e-6


def test_second_link_forced_to_fail_then_direct(breakdown) -> None:
    A, b, exact = breakdown
    chain = FallbackChain((KrylovLink("gmres", "ilu", maxiter=1), DirectLink()))
    calls = []
    res = chain.solve(A, b, preconditioner="none", rtol=RTOL, callback=calls.append)
    assert res.converged and res.fallbacks == ["gmres+ilu", "direct"] and res.method == "direct"
    assert "gmres+ilu: not converged after 1 iterations" in res.message
    assert _rel(res.x, exact) <= 1e-12 and len(calls) >= 1
    # iterations and timings cover every attempt
    assert res.iterations >= 1 + 1 and set(res.timings) == {"preconditioner", "solve"}


def test_every_link_fails_gives_the_best_iterate(breakdown) -> None:
    A, b, _ = breakdown
    chain = FallbackChain((KrylovLink("gmres", "ilu", maxiter=1), DirectLink(max_n=10)))
    with pytest.warns(ConvergenceWarning, match="fallback chain"):
        res = chain.solve(A, b, preconditioner="none", rtol=RTOL)
    assert not res.converged and res.fallbacks == ["gmres+ilu", "direct"]
    assert "direct skipped: n = 288 is above its max_n = 10" in res.message
    # the best attempt: gmres+ilu's one iteration, not qmr's breakdown at x0 = 0
    assert res.method == "gmres" and res.residual_norm < 1e-2
    assert res.residual_norm == pytest.approx(_rel(A @ res.x, b), rel=1e-9)


def test_nothing_factorises_a_singular_matrix() -> None:
    A = sp.csr_array(sp.diags_array(np.r_[1.0, np.zeros(9)]))
    with pytest.raises(SingularSystemError) as info:
        DEFAULT_CHAIN.solve(A, np.ones(10))
    msg = str(info.value)
    assert "qmr+jacobi failed" in msg and "gmres+ilu failed" in msg and "direct failed" in msg


def test_a_preconditioner_that_refuses_the_matrix_is_a_failed_link() -> None:
    A = convection_diffusion(10)  # not symmetric: ic refuses it
    b = np.ones(A.shape[0])
    res = DEFAULT_CHAIN.solve(A, b, preconditioner="ic", rtol=RTOL)
    assert res.converged and res.fallbacks == ["gmres+ilu"] and "qmr+ic failed" in res.message


def test_argument_errors_are_raised_not_fallen_back() -> None:
    A = convection_diffusion(6)
    with pytest.raises(InputError, match="rtol"):
        DEFAULT_CHAIN.solve(A, np.ones(36), rtol=-1.0)
    with pytest.raises(InputError, match="b must have shape"):
        DEFAULT_CHAIN.solve(A, np.ones(5))
    with pytest.raises(UnknownNameError):
        DEFAULT_CHAIN.solve(A, np.ones(36), method="nope")


def test_start_and_names(breakdown) -> None:
    A, b, exact = breakdown
    res = DEFAULT_CHAIN.solve(A, b, preconditioner="none", start="direct")
    assert res.converged and res.fallbacks == ["direct"] and _rel(res.x, exact) <= 1e-12
    with pytest.raises(InputError, match="start"):
        DEFAULT_CHAIN.solve(A, b, start="cg+amg")
    assert FallbackChain.from_names(["gmres+ilu", "direct"]) == DEFAULT_CHAIN
    assert DEFAULT_CHAIN.names == ("gmres+ilu", "direct")
    with pytest.raises(InputError, match="method\\+preconditioner"):
        FallbackChain.from_names(["gmres"])
    with pytest.raises(UnknownNameError):
        FallbackChain.from_names(["gmres+nope"])


def test_a_link_equal_to_the_request_is_not_tried_twice(breakdown) -> None:
    A, b, _ = breakdown
    res = DEFAULT_CHAIN.solve(A, b, method="gmres", preconditioner="ilu", maxiter=1)
    assert res.fallbacks == ["direct"] and res.converged


def _poisson(problem, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return solve_poisson(**problem.arguments(), laplacian="consistent", **kw)


@pytest.mark.parametrize("boundary", ["dirichlet", "neumann"])
def test_solve_poisson_reports_what_it_fell_back_to(boundary: str) -> None:
    """maxiter = 2 makes the requested solve fail; on the floating problem the second
    (gauge) solve starts at the link that solved the first one."""
    p = box_problem(2, 12, disorder="jittered", boundary=boundary)
    plain = _poisson(p, maxiter=2)
    res = _poisson(p, maxiter=2, fallback=DEFAULT_CHAIN)
    assert not plain.converged and plain.fallbacks == []
    assert res.converged and res.fallbacks == ["gmres+ilu"] and "gmres+ilu" in res.message
    assert (res.method, res.preconditioner) == ("gmres", "ilu")
    exact = spla.spsolve(res.matrix.tocsc(), res.rhs)
    assert _rel(res.u, exact) <= 1e-5
    reference = _poisson(p)  # the requested method with its default maxiter
    assert _rel(res.u, reference.u) <= 1e-5
