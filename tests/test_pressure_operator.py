"""The matrix-free pressure operator against K assembled, and the step run both ways.

K = (1 - theta) C V_F^-1 C^T + theta S applied from its factors
(:class:`isph.flow.projection.pressure_operator.PressureOperator`) must be the matrix
:func:`~isph.flow.projection.sparse.gram_product` forms (and a dense product of C and
S), with the same diagonal, the same pin and the same closed groups; a run with either
operator is the same run to the solver's tolerance.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
from test_projection import CASES, cavity, operators, shaken, tank

from isph.errors import UnknownNameError
from isph.flow.projection.gauge import floating_groups, pin
from isph.flow.projection.pressure_operator import (
    PRESSURE_OPERATORS,
    AssembledPressure,
    PressureOperator,
)
from isph.flow.simulation import Simulation


def _parts(proj):
    K = proj.K
    return K.C.toarray(), K.inverse_volume, K.theta, None if K.S is None else K.S.toarray()


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("theta", [0.0, 0.1, 0.4])
def test_the_matrix_free_product_is_the_assembled_matrix(name, theta):
    sim = CASES[name]()
    sim.scene.projection.stabilisation = theta
    _, ops, _ = operators(sim)
    K = ops.projection.K
    assert type(K) is PressureOperator  # the default
    C, w, _, S = _parts(ops.projection)
    dense = (1 - theta) * (C * w) @ C.T + (theta * S if theta else 0.0)
    A = K.tocsr()
    rng = np.random.default_rng(1)
    for x in (rng.standard_normal(K.shape[0]), np.ones(K.shape[0])):
        out = np.full(K.shape[0], np.nan)
        dot = K.matvec_dot(x, out)
        scale = np.abs(dense).max() * np.abs(x).max()
        np.testing.assert_allclose(out, dense @ x, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(out, A @ x, rtol=0, atol=1e-12 * scale)
        assert dot == pytest.approx(x @ (dense @ x), rel=1e-10, abs=1e-12 * scale * x.size)
    np.testing.assert_allclose(K.diagonal(), np.diag(dense), rtol=1e-12, atol=1e-15)
    # the pin: the gauge's on the assembled matrix
    groups = ops.groups
    b = rng.standard_normal(K.shape[0])
    Kp, bp = pin(K, b, groups)
    Ap, bpa = pin(sp.csr_matrix(A), b, groups)
    np.testing.assert_allclose(bp, bpa, rtol=0, atol=0)
    np.testing.assert_allclose(Kp.toarray(), Ap.toarray(), rtol=0, atol=1e-13 * np.abs(dense).max())
    np.testing.assert_allclose(Kp @ b, Ap @ b, rtol=0, atol=1e-12 * np.abs(dense).max() * 3)
    assert not K.pin.any()  # pinning made a new operator


@pytest.mark.parametrize("name", list(CASES))
def test_closed_groups_are_found_without_forming_k(name):
    sim = CASES[name]()
    _, ops, _ = operators(sim)
    K = ops.projection.K
    A = K.tocsr()
    got = floating_groups(K)
    want = floating_groups(A)
    assert [g.tolist() for g in got] == [g.tolist() for g in want]
    ncomp, labels = sp.csgraph.connected_components(A, directed=False)
    mine = K.component_labels()
    assert mine.max() + 1 == ncomp
    for c in range(ncomp):  # the same partition
        assert np.unique(mine[labels == c]).size == 1


def test_the_preconditioner_source_is_s_with_the_pin():
    sim = shaken(Simulation(cavity(10)), 0.25)
    _, ops, _ = operators(sim)
    K = ops.projection.K
    Kp = K.pinned(ops.groups)
    S = K.S.toarray()
    d = np.zeros(K.shape[0])
    d[ops.groups[0][0]] = np.mean(K.diagonal())
    np.testing.assert_allclose(Kp.approximation().toarray(), S + np.diag(d), rtol=0, atol=1e-15)
    assembled = AssembledPressure(K.C0, K.R, K.inverse_volume, K.theta, K.S).pinned(ops.groups)
    np.testing.assert_allclose(assembled.approximation().toarray(), Kp.toarray(), atol=1e-12)


def _run(scene, operator, steps, shake=0.0):
    scene = dataclasses.replace(
        scene, projection=dataclasses.replace(scene.projection, operator=operator)
    )
    scene.solver.rtol = 1e-11
    sim = Simulation(scene)
    if shake:
        shaken(sim, shake)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.mark.parametrize(
    "make, shake",
    [(lambda: cavity(10), 0.2), (lambda: tank(10), 0.0), (lambda: cavity(4, dim=3), 0.2)],
    ids=["cavity", "tank", "3D box"],
)
def test_a_run_is_the_same_with_either_operator(make, shake):
    """Lagrangian steps (walls, a lid, a free surface, 3D) both ways, solved to 1e-11:
    the same particles to the solver's tolerance."""
    a = _run(make(), "matrix_free", 12, shake)
    b = _run(make(), "assembled", 12, shake)
    dx = a.scene.dx
    assert np.abs(a.particles.x - b.particles.x).max() < 1e-7 * dx
    vs = max(np.abs(b.particles.v).max(), 1e-300)
    assert np.abs(a.particles.v - b.particles.v).max() < 1e-6 * vs
    ps = max(np.abs(b.particles.p).max(), 1e-300)
    assert np.abs(a.particles.p - b.particles.p).max() < 1e-6 * ps
    assert all(r.converged for r in a.records)


def test_an_unknown_operator_names_the_valid_ones():
    scene = cavity(4)
    scene.projection.operator = "sparse"
    with pytest.raises(UnknownNameError, match=r"assembled.*matrix_free|matrix_free.*assembled"):
        scene.check()
    assert set(PRESSURE_OPERATORS.names()) == {"assembled", "matrix_free"}


@pytest.mark.parametrize("name", list(CASES))
def test_the_diagonal_bound_bounds_the_diagonal(name):
    """diag K <= (sum_k |R_ki| ||C0_k||_w)^2 + theta S_ii, with equality on the unknowns
    whose row of C is one row of C0 (the bound the closed-group test rules groups open
    with); the groups found are those of the assembled K; the signs of diag K without
    forming it.  (The exact diagonal took a tenth of the 3D dam break's step.)"""
    sim = CASES[name]()
    sim.scene.projection.stabilisation = 0.2
    _, ops, _ = operators(sim)
    K = ops.projection.K
    exact, bound = np.diag(K.toarray()), K.diagonal_bound()
    assert np.all(bound >= exact * (1 - 1e-12))
    single = np.diff(K.RT.indptr) == 1
    np.testing.assert_allclose(bound[single], exact[single], rtol=1e-12)
    # the solvers' sign test reads the signs without the exact diagonal
    K._diag = None
    np.testing.assert_array_equal(K.diagonal_signs(), np.sign(exact))
    assert K._diag is None
    groups = floating_groups(K)
    assembled = floating_groups(sp.csr_matrix(K.tocsr()))
    assert len(groups) == len(assembled)
    for g, h in zip(groups, assembled, strict=True):
        np.testing.assert_array_equal(g, h)
