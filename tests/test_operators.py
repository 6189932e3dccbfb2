"""SPH operators as pair weights: exactness on polynomials, brute-force cross-checks.

References are independent of the code under test: analytic gradients and
Laplacians of linear and quadratic fields (the operators claim exactness for
them on any non-degenerate neighbourhood, truncated supports included), the
quartic kernel derivative written out here from Liu & Liu (2003) eq. (3.13),
and plain numpy loops over the neighbour CSR.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from isph.errors import NeighbourError
from isph.geometry import jitter, lattice, random_cloud
from isph.kernels import KERNELS, get_kernel
from isph.neighbours import NeighbourList, find_neighbours
from isph.operators import (
    apply_weights,
    corrected_gradient_weights,
    divergence,
    gradient,
    kernel_gradient_factor,
    least_squares_weights,
    neumann_laplacian_weights,
)

QUARTIC_SIGMA = {1: 1.0, 2: 15.0 / (7.0 * math.pi), 3: 315.0 / (208.0 * math.pi)}


def quartic_dwdr(R: np.ndarray, h: np.ndarray, d: int) -> np.ndarray:
    """dW/dR of the Liu quartic, sigma_d / h^d (-9/4 R + 19/8 R^2 - 5/8 R^3), R < 2."""
    poly = -9.0 / 4.0 * R + 19.0 / 8.0 * R**2 - 5.0 / 8.0 * R**3
    return np.where(R < 2.0, QUARTIC_SIGMA[d] / h**d * poly, 0.0)


def cloud(d: int, kind: str, m: int, seed: int = 0) -> tuple[np.ndarray, float]:
    """Points in [0, 1]^d with spacing ~ 1/m: jittered lattice or uniformly random."""
    dx = 1.0 / m
    lo, hi = np.zeros(d), np.ones(d)
    if kind == "jittered":
        return jitter(lattice(lo, hi, dx), dx, 0.5, seed), dx
    return random_cloud(lo, hi, m**d, seed), dx


def variable_h(n: int, base: float, seed: int) -> np.ndarray:
    return base * np.random.default_rng(seed).uniform(0.9, 1.2, n)


def volumes(n: int, dx: float, d: int, seed: int) -> np.ndarray:
    return dx**d * np.random.default_rng(seed + 1).uniform(0.7, 1.3, n)


def near_boundary(points: np.ndarray, width: float) -> np.ndarray:
    """Particles closer than `width` to a face of the unit box (truncated support)."""
    return (np.minimum(points, 1.0 - points) < width).any(axis=1)


def csr_loop(nl: NeighbourList, w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Reference contraction out_i = sum_j w_ij u_j, written as a plain loop."""
    out = np.zeros((nl.n, *w.shape[1:], *u.shape[1:]))
    for i in range(nl.n):
        for p in range(nl.indptr[i], nl.indptr[i + 1]):
            out[i] += np.multiply.outer(w[p], u[nl.indices[p]])
    return out


# --- kernel_gradient_factor -------------------------------------------------


@pytest.mark.parametrize("d", [1, 2, 3])
def test_kernel_gradient_factor_matches_quartic_formula(d: int) -> None:
    rng = np.random.default_rng(d)
    n = {1: 60, 2: 200, 3: 300}[d]
    x = rng.random((n, d))
    h = rng.uniform(0.1, 0.25, n) * (2.0 if d == 1 else 1.0)
    nl = find_neighbours(x, h)
    F = kernel_gradient_factor(nl, "quartic")
    rows = nl.rows()
    # brute force over all (i, j), read at the stored pairs
    diff = x[:, None, :] - x[None, :, :]
    r = np.linalg.norm(diff, axis=2)[rows, nl.indices]
    hij = 0.5 * (h[:, None] + h[None, :])[rows, nl.indices]
    self_pair = rows == nl.indices
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = np.where(self_pair, 0.0, quartic_dwdr(r / hij, hij, d) / (hij * r))
    assert np.all(F[self_pair] == 0.0)
    # absolute scale sigma / h^(d+2): F passes through zero inside the support
    np.testing.assert_allclose(F, ref, rtol=1e-10, atol=1e-13 / hij.min() ** (d + 2))
    assert np.any(F > 0) and np.any(F < 0)  # the quartic's dW/dR changes sign before R = 2


@pytest.mark.parametrize("name", KERNELS.names())
@pytest.mark.parametrize("d", [1, 2, 3])
def test_kernel_gradient_factor_is_dW_dr_over_r(name: str, d: int) -> None:
    """F_ij = (dW/dr)/r: compare with a central difference of W itself."""
    rng = np.random.default_rng(7)
    x = rng.random((80, d))
    h = rng.uniform(0.15, 0.3, 80)
    k = get_kernel(name)
    nl = find_neighbours(x, h, support=k.support)
    F = kernel_gradient_factor(nl, name)
    hij = nl.pair_h()
    off = nl.rows() != nl.indices
    r = nl.r[off]
    eps = 1e-6 * hij[off]
    dwdr = (k.W(r + eps, hij[off], d) - k.W(r - eps, hij[off], d)) / (2 * eps)
    scale = np.abs(k.W(np.zeros(1), hij[off], d)) / hij[off] ** 2
    np.testing.assert_allclose(F[off] * r, dwdr, rtol=1e-6, atol=1e-7 * scale.max())


# --- corrected gradient (Bonet-Lok) -----------------------------------------


@pytest.mark.parametrize("kind", ["jittered", "random"])
@pytest.mark.parametrize("d", [1, 2, 3])
def test_corrected_gradient_exact_for_linear_fields(d: int, kind: str) -> None:
    m = {1: 40, 2: 20, 3: 8}[d]
    x, dx = cloud(d, kind, m, seed=d)
    n = x.shape[0]
    h = variable_h(n, 1.5 * dx if kind == "random" else 1.3 * dx, seed=d)
    v = volumes(n, dx, d, seed=d)
    nl = find_neighbours(x, h)
    w = corrected_gradient_weights(nl, v)
    a = np.array([1.7, -0.6, 2.3])[:d]
    u = 0.4 + x @ a
    g = gradient(nl, w, u)
    np.testing.assert_allclose(g, np.broadcast_to(a, g.shape), rtol=0, atol=1e-10)
    assert near_boundary(x, dx).sum() > 0  # the truncated supports are part of the check
    # a vector field x -> B x has divergence trace(B)
    B = np.random.default_rng(3).normal(size=(d, d))
    np.testing.assert_allclose(divergence(nl, w, x @ B.T), np.trace(B), atol=1e-10)
    # constants are annihilated exactly by construction (w_ii = -sum_j w_ij)
    np.testing.assert_allclose(gradient(nl, w, np.full(n, 3.0)), 0.0, atol=1e-11)


# --- least-squares fits -------------------------------------------------------


def quadratic(x: np.ndarray, seed: int = 0):
    """(u, grad u, Lap u) of a random full quadratic u = c + b.x + x^T Q x / 2."""
    d = x.shape[1]
    rng = np.random.default_rng(seed)
    c, b = rng.normal(), rng.normal(size=d)
    Q = rng.normal(size=(d, d))
    Q = Q + Q.T
    u = c + x @ b + 0.5 * np.einsum("ia,ab,ib->i", x, Q, x)
    return u, b + x @ Q, np.trace(Q)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_least_squares_order2_exact_for_quadratics(d: int) -> None:
    m = {1: 40, 2: 20, 3: 8}[d]
    x, dx = cloud(d, "jittered", m, seed=10 + d)
    n = x.shape[0]
    h = variable_h(n, 1.4 * dx, seed=d)
    v = volumes(n, dx, d, seed=d)
    nl = find_neighbours(x, h)
    w = least_squares_weights(nl, v, order=2)
    assert w.shape == (nl.nnz, d + 1)
    u, gu, lap = quadratic(x, seed=d)
    out = apply_weights(nl, w, u)
    # every particle counts, the ones whose support leaves the box included
    np.testing.assert_allclose(out[:, :d], gu, rtol=0, atol=1e-8)
    np.testing.assert_allclose(out[:, d], lap, rtol=0, atol=1e-6 * abs(lap) + 1e-6)
    assert near_boundary(x, dx).any()


def test_apply_weights_reads_column_slices_in_place() -> None:
    """A slice of a fit's columns (the gradient part of a quadratic fit) and a strided
    field are contracted where they lie, to the same numbers as their copies; a
    field with the wrong row count is refused."""
    x, dx = cloud(2, "jittered", 12, seed=3)
    nl = find_neighbours(x, 1.4 * dx)
    w = least_squares_weights(nl, volumes(x.shape[0], dx, 2, seed=1), order=2)
    field = np.random.default_rng(0).standard_normal((x.shape[0], 4))
    grad = w[:, :2]
    assert not grad.flags.c_contiguous and not field[:, ::2].flags.c_contiguous
    expected = apply_weights(nl, grad.copy(), field[:, ::2].copy())
    np.testing.assert_array_equal(apply_weights(nl, grad, field[:, ::2]), expected)
    rows = np.arange(0, x.shape[0], 3)
    np.testing.assert_array_equal(
        apply_weights(nl, grad, field[:, 1], rows=rows),
        apply_weights(nl, grad.copy(), field[:, 1].copy(), rows=rows),
    )
    with pytest.raises(ValueError):
        apply_weights(nl, grad, field[:-1])


@pytest.mark.parametrize("d", [1, 2, 3])
def test_least_squares_order1_exact_for_linear_fields(d: int) -> None:
    x, dx = cloud(d, "random", {1: 40, 2: 20, 3: 8}[d], seed=20 + d)
    n = x.shape[0]
    nl = find_neighbours(x, {1: 3.0, 2: 1.6, 3: 1.6}[d] * dx)
    w = least_squares_weights(nl, volumes(n, dx, d, seed=d), order=1)
    a = np.array([0.3, 1.1, -2.0])[:d]
    out = apply_weights(nl, w, 5.0 + x @ a)
    np.testing.assert_allclose(out[:, :d], np.broadcast_to(a, (n, d)), rtol=0, atol=1e-9)
    # order 1 returns no Laplacian: its column is zero
    assert np.all(w[:, d] == 0.0)


def test_least_squares_rows_subset_leaves_other_rows_zero() -> None:
    x, dx = cloud(2, "jittered", 12, seed=3)
    nl = find_neighbours(x, 1.5 * dx)
    rows = np.zeros(nl.n, dtype=bool)
    rows[::3] = True
    full = least_squares_weights(nl, dx * dx)
    part = least_squares_weights(nl, dx * dx, rows=rows)
    pair_rows = nl.rows()
    sel = rows[pair_rows]
    np.testing.assert_array_equal(part[sel], full[sel])
    assert np.all(part[~sel] == 0.0)


def test_least_squares_rejects_bad_order() -> None:
    x, dx = cloud(2, "jittered", 6)
    nl = find_neighbours(x, 1.3 * dx)
    with pytest.raises(ValueError, match="order"):
        least_squares_weights(nl, dx * dx, order=3)


# --- Neumann-constrained Laplacian rows ----------------------------------------


@pytest.mark.parametrize("d", [2, 3])
def test_neumann_laplacian_weights_exact_for_quadratics(d: int) -> None:
    """sum_j w_ij u_j - c_i g_i = Lap u with g = n . grad u exact, any unit normal."""
    m = {2: 16, 3: 7}[d]
    x, dx = cloud(d, "jittered", m, seed=30 + d)
    n = x.shape[0]
    rng = np.random.default_rng(d)
    h = variable_h(n, 1.4 * dx, seed=d)
    v = volumes(n, dx, d, seed=d)
    nl = find_neighbours(x, h)
    rows = near_boundary(x, 1.5 * dx)  # boundary-like particles, one-sided supports
    rows[rng.random(n) < 0.2] = True  # and some interior ones
    normals = np.zeros((n, d))
    nr = rng.normal(size=(n, d))
    normals[rows] = (nr / np.linalg.norm(nr, axis=1)[:, None])[rows]
    u, gu, lap = quadratic(x, seed=40 + d)
    g = np.einsum("ia,ia->i", normals, gu)
    w, c = neumann_laplacian_weights(nl, v, "quartic", normals, rows)
    assert w.shape == (nl.nnz,) and c.shape == (n,)
    lhs = apply_weights(nl, w, u) - c * g
    np.testing.assert_allclose(lhs[rows], lap, rtol=0, atol=1e-6 * abs(lap) + 1e-6)
    # rows outside the mask are zero, and their g coefficient too
    assert np.all(w[~rows[nl.rows()]] == 0.0)
    assert np.all(c[~rows] == 0.0)
    # a genuine constraint: g enters the row (c != 0) at the masked particles
    assert np.all(np.abs(c[rows]) > 0.0)


def test_neumann_rows_are_not_the_unconstrained_fit() -> None:
    """The constraint is active: on a non-quadratic field the constrained Laplacian
    rows differ from those of the free fit (both are exact only on quadratics)."""
    x, dx = cloud(2, "jittered", 12, seed=5)
    n = x.shape[0]
    nl = find_neighbours(x, 1.5 * dx)
    rows = near_boundary(x, 1.1 * dx)
    normals = np.zeros((n, 2))
    normals[rows] = [0.0, 1.0]
    w, _ = neumann_laplacian_weights(nl, dx * dx, "quartic", normals, rows)
    free = least_squares_weights(nl, dx * dx)[:, 2]
    u = np.cos(3 * x[:, 0] + 2 * x[:, 1])  # not quadratic: the fits disagree
    assert not np.allclose(apply_weights(nl, w, u)[rows], apply_weights(nl, free, u)[rows])


# --- contraction helpers --------------------------------------------------------


def test_apply_weights_gradient_divergence_match_a_csr_loop() -> None:
    rng = np.random.default_rng(11)
    x = rng.random((120, 3))
    nl = find_neighbours(x, rng.uniform(0.15, 0.25, 120))
    w1 = rng.normal(size=nl.nnz)
    w3 = rng.normal(size=(nl.nnz, 3))
    s = rng.normal(size=nl.n)
    vec = rng.normal(size=(nl.n, 3))
    np.testing.assert_allclose(apply_weights(nl, w1, s), csr_loop(nl, w1, s), rtol=1e-13)
    np.testing.assert_allclose(apply_weights(nl, w1, vec), csr_loop(nl, w1, vec), rtol=1e-13)
    ref = csr_loop(nl, w3, vec)  # (n, 3, 3): out[i, a, b] = sum_j w_ij,a u_j,b
    assert apply_weights(nl, w3, vec).shape == (nl.n, 3, 3)
    np.testing.assert_allclose(apply_weights(nl, w3, vec), ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(gradient(nl, w3, s), csr_loop(nl, w3, s), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        divergence(nl, w3, vec), np.trace(ref, axis1=1, axis2=2), rtol=1e-12, atol=1e-12
    )
    rows = rng.random(nl.n) < 0.3  # the listed rows as in the full contraction, the rest 0
    part = apply_weights(nl, w3, vec, rows=rows)
    np.testing.assert_allclose(part[rows], ref[rows], rtol=1e-12, atol=1e-13)
    assert not part[~rows].any()
    np.testing.assert_array_equal(apply_weights(nl, w3, vec, rows=np.flatnonzero(rows)), part)


# --- degenerate neighbourhoods ----------------------------------------------------


def _good_cluster_plus(bad: np.ndarray, d: int) -> tuple[np.ndarray, int]:
    """A well-spread cluster, then the degenerate particles far away (from index k)."""
    good, _ = cloud(d, "jittered", {2: 6, 3: 4}[d], seed=1)
    return np.concatenate([good, bad + 10.0]), good.shape[0]


def test_collinear_particles_in_2d_name_the_first_degenerate_particle() -> None:
    line = np.stack([np.linspace(0, 1, 8), np.zeros(8)], axis=1)
    x, first = _good_cluster_plus(line, 2)
    nl = find_neighbours(x, 0.25)
    for call in (
        lambda: least_squares_weights(nl, 1.0, order=2),
        lambda: least_squares_weights(nl, 1.0, order=1),
        lambda: corrected_gradient_weights(nl, 1.0),
    ):
        with pytest.raises(NeighbourError, match=rf"particles? {first}\b") as info:
            call()
        assert info.value.particles[0] == first


def test_coplanar_particles_in_3d_raise() -> None:
    g = np.linspace(0, 1, 5)
    plane = np.stack([a.ravel() for a in np.meshgrid(g, g, [0.0], indexing="ij")], axis=1)
    x, first = _good_cluster_plus(plane, 3)
    nl = find_neighbours(x, 0.4)
    with pytest.raises(NeighbourError, match=rf"particles? {first}\b"):
        least_squares_weights(nl, 1.0)
    with pytest.raises(NeighbourError, match=rf"particles? {first}\b"):
        corrected_gradient_weights(nl, 1.0)


def test_too_few_neighbours_for_a_quadratic_fit_raise() -> None:
    """Four non-collinear neighbours determine a 2D gradient but not 5 quadratic terms."""
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    nl = find_neighbours(pts, np.array([0.8, 1.2, 1.2, 1.2, 1.2]))
    assert nl.counts()[0] == 4
    corrected_gradient_weights(nl, 1.0)  # fine: B_0 is regular
    with pytest.raises(NeighbourError, match=r"particles 0, .*neighbour counts 4, ") as info:
        least_squares_weights(nl, 1.0, order=2)
    assert info.value.particles[0] == 0  # and every other particle: each has <= 4 neighbours


def test_isolated_particle_raises_with_its_index() -> None:
    x, dx = cloud(2, "jittered", 6)
    x = np.concatenate([x[:10], [[50.0, 50.0]], x[10:]])
    nl = find_neighbours(x, 1.3 * dx)
    with pytest.raises(NeighbourError, match=r"particle 10\b"):
        corrected_gradient_weights(nl, dx * dx)


def test_neighbour_range_matches_brute_force() -> None:
    from isph.operators import neighbour_range

    rng = np.random.default_rng(3)
    x = rng.random((300, 2))
    u = rng.standard_normal((300, 2))
    nl = find_neighbours(x, 0.06, support=2.0)
    lo, hi = neighbour_range(nl, u)
    lo1, hi1 = neighbour_range(nl, u[:, 0])
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    for i in range(x.shape[0]):
        near = d[i] < 0.12
        np.testing.assert_array_equal(lo[i], u[near].min(axis=0))
        np.testing.assert_array_equal(hi[i], u[near].max(axis=0))
    np.testing.assert_array_equal(lo1, lo[:, 0])
    np.testing.assert_array_equal(hi1, hi[:, 0])
