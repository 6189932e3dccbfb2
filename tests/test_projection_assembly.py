"""The projection's assembly kernels against independent implementations (scipy, numpy)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from isph.flow.projection.galerkin import compact_laplacian
from isph.flow.projection.sparse import from_entries, gram_product, transpose, weighted_product
from isph.neighbours import find_neighbours
from isph.operators import kernel_gradient_factor
from isph.poisson.laplacian import ETA2


def _random(rows, cols, density, seed):
    return sp.random(rows, cols, density=density, random_state=seed, format="csr")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_products_equal_scipy_to_round_off(seed):
    rng = np.random.default_rng(seed)
    A, B = _random(40, 60, 0.08, seed), _random(60, 30, 0.1, seed + 10)
    w = rng.uniform(0.5, 2.0, 60)
    AB = weighted_product(A, B, w, ordered=True)
    assert AB.has_sorted_indices
    np.testing.assert_allclose(AB.toarray(), (A @ sp.diags(w) @ B).toarray(), atol=1e-14)
    np.testing.assert_array_equal(transpose(A).toarray(), A.T.toarray())
    S = _random(40, 40, 0.1, seed + 20)
    S = (S + S.T).tocsr()  # K's S is symmetric, and only its upper triangle is read
    K = gram_product(A, w, 0.7, S, 0.3)
    ref = 0.7 * A @ sp.diags(w) @ A.T + 0.3 * S
    assert K.has_sorted_indices
    np.testing.assert_allclose(K.toarray(), ref.toarray(), atol=1e-14)
    # an empty row and an empty S still give the right shape and values
    A = sp.csr_matrix(A.multiply(np.arange(40)[:, None] != 5))
    np.testing.assert_allclose(
        gram_product(A, w).toarray(), (A @ sp.diags(w) @ A.T).toarray(), atol=1e-14
    )


def test_compact_laplacian_equals_its_pairwise_formula():
    """S from its definition, pair by pair in numpy, on a jittered cloud with
    boundary particles and some fluid taken out of the unknowns (a surface)."""
    rng = np.random.default_rng(3)
    g = np.arange(12) / 12
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + rng.uniform(-0.02, 0.02, (144, 2))
    h = 1.3 / 12
    nl = find_neighbours(x, h, support=2.0)
    volume = rng.uniform(0.8, 1.2, x.shape[0]) / 144
    fluid = rng.random(x.shape[0]) > 0.15
    unknown = fluid & (rng.random(x.shape[0]) > 0.1)
    kgf = kernel_gradient_factor(nl, "quartic")
    S = compact_laplacian(nl, kgf, volume, unknown, fluid).toarray()
    idx = np.flatnonzero(unknown)
    where = {p: k for k, p in enumerate(idx)}
    ref = np.zeros((idx.size, idx.size))
    for i in idx:
        for p in range(nl.indptr[i], nl.indptr[i + 1]):
            j = nl.indices[p]
            if j == i or not fluid[j]:
                continue
            r2 = nl.r[p] ** 2
            c = -2 * volume[i] * volume[j] * kgf[p] * r2 / (r2 + ETA2 * h * h)
            ref[where[i], where[i]] += c
            if unknown[j]:
                ref[where[i], where[j]] -= c
    np.testing.assert_allclose(S, ref, rtol=1e-12, atol=1e-15 * np.abs(ref).max())
    np.testing.assert_allclose(S, S.T, atol=1e-14 * np.abs(S).max())


def test_from_entries_is_scipys_coo_conversion():
    """Unique (row, column) entries in any order give scipy's canonical CSR, entry for
    entry (sorted columns, every row, empty rows and columns included)."""
    rng = np.random.default_rng(7)
    shape = (60, 45)
    flat = rng.choice(shape[0] * shape[1], size=700, replace=False)  # unique, shuffled
    rows, cols = np.divmod(flat, shape[1])
    vals = rng.standard_normal(flat.size)
    vals[:5] = 0.0  # explicit zeros are kept, as scipy keeps them
    got = from_entries(rows, cols, vals, shape)
    want = sp.csr_matrix((vals, (rows, cols)), shape=shape)
    want.sum_duplicates()
    assert got.shape == want.shape and got.nnz == want.nnz == flat.size
    np.testing.assert_array_equal(got.indptr, want.indptr)
    np.testing.assert_array_equal(got.indices, want.indices)
    np.testing.assert_array_equal(got.data, want.data)
