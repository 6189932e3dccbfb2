"""Fixes the stress suite found in solve_poisson, each against a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from isph.errors import InputError, NeighbourError
from isph.poisson import solve_poisson
from isph.poisson.gallery import box_problem, manufactured


@pytest.mark.parametrize("laplacian", ["brookshaw", "consistent"])
@pytest.mark.parametrize("length", [1e3, 1e10, 1e-10])
def test_the_size_of_the_domain_does_not_change_the_solution(laplacian: str, length: float):
    """Lengths x L, f / L^2: the same u.  Before: at L = 1e10 the Dirichlet values
    swamped ||b|| and the initial guess 'converged' (error 0.88)."""
    p = box_problem(2, 12, disorder="jittered")
    ref = solve_poisson(**p.arguments(), laplacian=laplacian)
    kw = p.arguments() | dict(points=p.points * length, h=p.h * length,
                              volume=p.volume * length**2, f=p.f / length**2)  # fmt: skip
    res = solve_poisson(**kw, laplacian=laplacian)
    assert res.converged and res.iterations > 0
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-6 * np.abs(ref.u).max())
    assert p.error(res.u) == pytest.approx(p.error(ref.u), rel=1e-3)


def test_residual_is_relative_to_the_rows_with_unknowns() -> None:
    p = box_problem(2, 10, disorder="jittered")
    res = solve_poisson(**p.arguments())
    d = res.dirichlet
    assert d.sum() == p.dirichlet[0].sum()
    np.testing.assert_array_equal(res.u[d], p.exact[d])  # the values, exactly
    r = np.linalg.norm(res.rhs - res.matrix @ res.u)
    assert res.residual_norm == pytest.approx(r / np.linalg.norm(res.rhs[~d]), rel=1e-12)


def test_callback_sees_the_dirichlet_values() -> None:
    p = box_problem(2, 8, disorder="jittered")
    mask, values = p.dirichlet
    seen = []
    solve_poisson(**p.arguments(), callback=lambda xk: seen.append(xk[mask].copy()))
    assert seen and all(np.array_equal(s, values[mask]) for s in seen)


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_extreme_data_solve_and_report_a_finite_residual(scale: float) -> None:
    """f, g x 1e200: the residual had been NaN (||b||^2 = inf) and 'converged'."""
    p = box_problem(2, 10, disorder="jittered")
    mask, values = p.dirichlet
    ref = solve_poisson(**p.arguments())
    res = solve_poisson(**(p.arguments() | dict(f=p.f * scale, dirichlet=(mask, values * scale))))
    assert res.converged and np.isfinite(res.residual_norm) and res.residual_norm <= 1e-8
    np.testing.assert_allclose(res.u / scale, ref.u, rtol=1e-9)


def test_an_isolated_coincident_pair_is_named() -> None:
    """Its rows are zero (brookshaw weighs a pair at distance 0 by 0): the error named
    the preconditioner's zero diagonal, not the particles."""
    p = box_problem(2, 8)
    pts = np.vstack([p.points, [[3.0, 3.0], [3.0, 3.0]]])
    u, _, f = manufactured(pts)
    mask = np.append(p.dirichlet[0], [False, False])
    with pytest.raises(NeighbourError, match="coincide") as info:
        solve_poisson(pts, f, volume=p.volume, h=p.h, dirichlet=(mask, u))
    assert info.value.particles == (pts.shape[0] - 2, pts.shape[0] - 1)


def test_coefficients_that_overflow_name_h() -> None:
    p = box_problem(2, 8, disorder="jittered")
    s = 1e-120
    kw = p.arguments() | dict(points=p.points * s, h=p.h * s, volume=p.volume * s**2)
    with pytest.raises(InputError, match=r"^h, volume: .*overflow"):
        solve_poisson(**kw)


def test_degenerate_consistent_rows_are_all_named() -> None:
    p = box_problem(2, 8, disorder="jittered")
    far = np.array([[5.0, 5.0], [5.0, 5.0 + 0.5 * p.h], [9.0, 9.0], [9.0 + 0.5 * p.h, 9.0]])
    pts = np.vstack([p.points, far])
    u, _, f = manufactured(pts)
    mask = np.append(p.dirichlet[0], np.zeros(4, dtype=bool))
    with pytest.raises(NeighbourError, match=r"particles .* \(4 in all\)") as info:
        solve_poisson(pts, f, volume=p.volume, h=p.h, dirichlet=(mask, u), laplacian="consistent")
    assert info.value.particles == tuple(range(p.n, p.n + 4))
