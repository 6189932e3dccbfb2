"""The wall fits' small dense kernels against LAPACK (numpy.linalg).

:mod:`isph.flow.projection.dense` replaces ``eigvalsh`` + ``solve`` in the fits of the
pressure space: its tridiagonal form must have M's eigenvalues, its Sturm counts
numpy's, its condition test numpy's decision away from the threshold, and its
Cholesky solve numpy's solution to the conditioning's round-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from isph.flow.projection.dense import (
    cholesky_solve,
    sturm_count,
    tridiagonal,
    well_conditioned,
)


def _matrices(seed: int, count: int):
    """Symmetric positive semi-definite normal matrices B W B^T (m 1..10), rows of B
    scaled over up to 8 decades: condition numbers from 1 to beyond 1e12."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        m = int(rng.integers(1, 11))
        k = int(rng.integers(max(1, m - 2), 60))
        B = rng.standard_normal((m, k)) * np.logspace(0, -rng.uniform(0, 8), m)[:, None]
        yield B @ np.diag(rng.uniform(0.1, 1.0, k)) @ B.T


def test_the_tridiagonal_form_has_the_eigenvalues_and_counts_of_the_matrix():
    rng = np.random.default_rng(3)
    for M in _matrices(1, 400):
        m = M.shape[0]
        d, e = tridiagonal(M, np.empty((m + 2, m)))
        T = np.diag(d) + np.diag(e[:-1], 1) + np.diag(e[:-1], -1)
        lam = np.linalg.eigvalsh(M)
        np.testing.assert_allclose(np.linalg.eigvalsh(T), lam, rtol=0, atol=1e-13 * lam[-1])
        for x in rng.uniform(lam[0], lam[-1], 3):
            if np.min(np.abs(lam - x)) > 1e-10 * lam[-1]:
                assert sturm_count(d, e, x) == np.sum(lam < x)


@pytest.mark.parametrize("maxcond", [1e6, 1e10])
def test_the_condition_test_decides_as_lapacks_eigenvalues(maxcond):
    decided = {True: 0, False: 0}
    for M in _matrices(2, 1500):
        m = M.shape[0]
        lam = np.linalg.eigvalsh(M)
        cond = lam[-1] / lam[0] if lam[0] > 0 else np.inf
        if abs(np.log(cond / maxcond)) < 1e-6:
            continue  # a tie at round-off: either answer is right
        ok = well_conditioned(M, maxcond, np.empty((m + 2, m)))
        assert ok == (lam[0] > 0 and cond <= maxcond), (m, cond)
        decided[ok] += 1
    assert min(decided.values()) > 100  # both answers were exercised


def test_an_indefinite_or_zero_matrix_is_not_well_conditioned():
    work = np.empty((5, 3))
    assert not well_conditioned(np.diag([1.0, -1e-3, 2.0]), 1e10, work)
    assert not well_conditioned(np.zeros((3, 3)), 1e10, work)
    assert well_conditioned(np.eye(3), 1.5, work)
    assert well_conditioned(np.diag([1.0, 2.9, 2.0]), 3.0, work)
    assert not well_conditioned(np.diag([1.0, 3.1, 2.0]), 3.0, work)


def test_the_cholesky_solve_is_lapacks_to_the_conditioning():
    rng = np.random.default_rng(5)
    for M in _matrices(4, 600):
        m = M.shape[0]
        lam = np.linalg.eigvalsh(M)
        if not lam[0] > 1e-12 * lam[-1]:
            continue
        b = rng.standard_normal(m)
        out = np.empty(m)
        assert cholesky_solve(M, b, np.empty((m, m)), out)
        ref = np.linalg.solve(M, b)
        cond = lam[-1] / lam[0]
        np.testing.assert_allclose(out, ref, rtol=0, atol=50 * cond * 2.2e-16 * np.abs(ref).max())
    assert not cholesky_solve(np.diag([1.0, -1.0]), np.ones(2), np.empty((2, 2)), np.empty(2))
