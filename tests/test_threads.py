"""The step's parallel numba kernels give the one-thread results.

Above :data:`isph.config.PARALLEL_THRESHOLD` items a kernel runs on every numba thread;
the threshold is set to zero here so that small scenes take the parallel path.  The
wall fits and their gathers are row by row (the same numbers whatever the threads);
the matrix-free K sums per-thread shares, so it matches to round-off.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from test_projection import cavity, operators, shaken

from isph import config
from isph.flow.simulation import Simulation

pytestmark = pytest.mark.skipif(
    numba.config.NUMBA_NUM_THREADS < 2, reason="one numba thread: no parallel path"
)


def _jittered_3d_cavity() -> Simulation:
    return shaken(Simulation(cavity(5, dim=3)), 0.2)


def _build(monkeypatch, parallel: bool):
    """The step operators and boundary data of a jittered 3D cavity on one or all threads."""
    monkeypatch.setattr(config, "PARALLEL_THRESHOLD", 0 if parallel else 10**12)
    _, ops, data = operators(_jittered_3d_cavity())
    return ops, data


def test_the_wall_fits_are_the_same_on_every_thread_count(monkeypatch):
    one, many = (_build(monkeypatch, p)[0].space for p in (False, True))
    assert one.R.nnz > one.unknowns.size and one.ghost.nnz > 0  # walls were fitted
    for a, b in ((one.R, many.R), (one.data, many.data), (one.ghost, many.ghost)):
        np.testing.assert_array_equal(a.indptr, b.indptr)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_array_equal(one.offset, many.offset)
    np.testing.assert_array_equal(one.wall_weight, many.wall_weight)


def test_the_matrix_free_product_is_the_same_on_every_thread_count(monkeypatch):
    one, many = (_build(monkeypatch, p)[0].projection.K for p in (False, True))
    assert one._y.shape[0] == 1 and many._y.shape[0] == numba.config.NUMBA_NUM_THREADS
    rng = np.random.default_rng(4)
    x = rng.standard_normal(one.shape[0])
    a, b = np.empty_like(x), np.empty_like(x)
    dot_a, dot_b = one.matvec_dot(x, a), many.matvec_dot(x, b)
    exact = one.tocsr() @ x
    scale = np.abs(exact).max()
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(b, exact, rtol=0, atol=1e-12 * scale)
    assert dot_b == pytest.approx(dot_a, rel=1e-12)
    again = np.empty_like(x)
    assert many.matvec_dot(x, again) == dot_b  # fixed blocks: the same sums every time
    np.testing.assert_array_equal(again, b)


def test_the_divergence_and_its_boundary_data_are_the_same_on_every_thread_count(monkeypatch):
    """The pair kernels (weights, their zero sums, C0, c_B, g_r, diag K) work row by
    row: bitwise the one-thread numbers."""
    (one, data_one), (many, data_many) = (_build(monkeypatch, p) for p in (False, True))
    one, many = one.projection, many.projection
    for a, b in ((one.C0, many.C0),):
        np.testing.assert_array_equal(a.indptr, b.indptr)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_array_equal(a.data, b.data)
    assert np.abs(data_one.c_b).max() > 0  # the lid moves: wall data were formed
    np.testing.assert_array_equal(data_one.c_b, data_many.c_b)
    np.testing.assert_array_equal(data_one.g_r, data_many.g_r)
    np.testing.assert_array_equal(one.K.diagonal(), many.K.diagonal())
    np.testing.assert_array_equal(one.K.component_labels(), many.K.component_labels())
