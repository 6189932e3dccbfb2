"""A Poisson system set up once and solved many times, against independent solves."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

import isph
from isph.errors import InputError, UnknownNameError
from isph.poisson import PoissonSystem, SolverOptions, poisson_system, solve_poisson
from isph.poisson.gallery import box_problem

RTOL = 1e-10


def _system(p) -> tuple[PoissonSystem, dict]:
    kw = p.arguments()
    f = kw.pop("f")
    kw.pop("points")
    return poisson_system(p.points, **kw), kw | {"f": f}


@pytest.mark.parametrize("boundary", ["dirichlet", "neumann"])
def test_one_set_up_solves_every_right_hand_side_as_solve_poisson_does(boundary):
    """Two right-hand sides on one system: solve_poisson's solutions, the
    preconditioner built once, a floating problem's gauge solve started from the
    last one's."""
    p = box_problem(2, 16, disorder="jittered", boundary=boundary)
    system, kw = _system(p)
    opts = SolverOptions(rtol=RTOL)
    f2 = kw["f"] * 0.5 + 1.0
    results = []
    for f in (kw["f"], f2):
        res = system.solve(f, options=opts)
        ref = solve_poisson(p.points, **dict(kw, f=f), rtol=RTOL)
        assert res.converged
        np.testing.assert_allclose(res.u, ref.u, atol=1e-8 * np.abs(ref.u).max())
        results.append(res)
    assert system.built == ("amg",)
    assert system.preconditioner("amg") is system.preconditioner("amg")
    assert results[1].timings["preconditioner"] < results[0].timings["preconditioner"]
    if boundary == "neumann":
        assert system.gauge is not None and results[1].auxiliary is not None


def test_the_system_as_a_preconditioner_for_scipys_solvers():
    """aspreconditioner() in scipy's CG: the direct solution of the same system in
    fewer iterations than CG alone (Dirichlet box, a symmetric system)."""
    p = box_problem(2, 24, disorder="lattice", boundary="dirichlet")
    system, kw = _system(p)
    A = system.solved_matrix
    b = system.solve(kw["f"], options=SolverOptions(rtol=RTOL)).rhs
    b = np.where(system.bc.dirichlet, 0.0, b)
    exact = spla.spsolve(A.tocsc(), b)
    counts = {}
    for name, M in (("none", None), ("amg", system.aspreconditioner("amg"))):
        seen = []
        x, info = spla.cg(A, b, rtol=1e-10, M=M, callback=lambda xk, seen=seen: seen.append(1),
                          maxiter=2000)  # fmt: skip
        assert info == 0
        np.testing.assert_allclose(x, exact, atol=1e-7 * np.abs(exact).max())
        counts[name] = len(seen)
    assert counts["amg"] < counts["none"] / 3


def test_solver_options_are_checked_by_name():
    p = box_problem(2, 8, boundary="dirichlet")
    system, kw = _system(p)
    with pytest.raises(UnknownNameError, match="method"):
        system.solve(kw["f"], options=SolverOptions(method="nope"))
    with pytest.raises(UnknownNameError, match="preconditioner"):
        system.solve(kw["f"], options=SolverOptions(preconditioner="nope"))
    with pytest.raises(InputError, match="rtol"):
        system.solve(kw["f"], options=SolverOptions(rtol=-1.0))
    with pytest.raises(InputError, match="maxiter"):
        system.solve(kw["f"], options=SolverOptions(maxiter=0))


def test_the_front_door_names_the_two_phase_api():
    assert isph.poisson_system is poisson_system and isph.SolverOptions is SolverOptions
