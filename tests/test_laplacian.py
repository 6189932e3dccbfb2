"""SPH Laplacian matrices: structure, a dense brute-force reference, exactness, null vectors.

The dense reference below is written from the formulas of the spec, not from
the code: the Liu quartic (Liu & Liu 2003, eq. 3.13) with its 1/h^d
normalisation at h_ij = (h_i + h_j)/2,

    F_ij = (1/h_ij) dW/dR(r/h_ij) r / (r^2 + 0.01 h_ij^2),
    brookshaw         a_ij = -2 V_j F_ij,
    variable_density  a_ij = -8 m_j / (rho_i + rho_j)^2 F_ij,  m_j = V_j rho_j,
    normalised        brookshaw / beta_i,  beta_i = -(1/d) sum_j V_j F_ij r_ij^2,

with a_ii = -sum_j a_ij, over all pairs r_ij < 2 h_ij found by a double loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from isph.errors import InputError, UnknownNameError
from isph.geometry import jitter, lattice
from isph.kernels import KERNELS, get_kernel
from isph.neighbours import find_neighbours
from isph.poisson.laplacian import LAPLACIANS, assemble_laplacian

SIGMA = {1: 1.0, 2: 15.0 / (7.0 * math.pi), 3: 315.0 / (208.0 * math.pi)}
RADIAL = ("brookshaw", "brookshaw_normalised", "variable_density")


def dwdr(R: np.ndarray, h: np.ndarray, d: int) -> np.ndarray:
    poly = -9.0 / 4.0 * R + 19.0 / 8.0 * R**2 - 5.0 / 8.0 * R**3
    return np.where(R < 2.0, SIGMA[d] / h**d * poly, 0.0)


def pair_factor(x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense F_ij (0 on the diagonal and outside the support) and r_ij."""
    n, d = x.shape
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    hij = 0.5 * (h[:, None] + h[None, :])
    near = (r < 2.0 * hij) & ~np.eye(n, dtype=bool)
    F = np.where(near, dwdr(r / hij, hij, d) / hij * r / (r**2 + 0.01 * hij**2), 0.0)
    return F, r


def second_moment(x: np.ndarray, h: np.ndarray, V: np.ndarray) -> np.ndarray:
    """beta_i = -(1/d) sum_j V_j F_ij r_ij^2."""
    F, r = pair_factor(x, h)
    return -(V[None, :] * F * r**2).sum(axis=1) / x.shape[1]


def dense_reference(x, h, V, rho=None, scheme="brookshaw") -> np.ndarray:
    """The radial Laplacians as dense matrices, straight from the formulas."""
    F, _ = pair_factor(x, h)
    if scheme == "variable_density":
        A = -8.0 * (V * rho)[None, :] / (rho[:, None] + rho[None, :]) ** 2 * F
    else:
        A = -2.0 * V[None, :] * F
    if scheme == "brookshaw_normalised":
        A /= second_moment(x, h, V)[:, None]
    A[np.diag_indices(x.shape[0])] = -A.sum(axis=1)
    return A


def random_cloud(n: int, d: int, seed: int):
    """Small random cloud with variable h, volume and density."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, d))
    spacing = n ** (-1.0 / d)
    h = 1.5 * spacing * rng.uniform(0.8, 1.25, n)
    V = spacing**d * rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.5, 2.0, n)
    return x, h, V, rho


def build(name: str, x, h, V, rho, kernel: str = "quartic"):
    k = get_kernel(kernel)
    nl = find_neighbours(x, h, support=k.support)
    scheme = LAPLACIANS.get(name)
    return nl, scheme.build(nl, V, rho if scheme.needs_density else None, k)


def density_for(name: str, rho):
    return rho if LAPLACIANS.get(name).needs_density else None


# --- structure, every registered scheme ------------------------------------------


@pytest.mark.parametrize("kernel", KERNELS.names())
@pytest.mark.parametrize("name", LAPLACIANS.names())
@pytest.mark.parametrize("d", [1, 2, 3])
def test_structure_zero_row_sums_and_constants(name: str, kernel: str, d: int) -> None:
    n = {1: 40, 2: 150, 3: 250}[d]
    x, h, V, rho = random_cloud(n, d, seed=d)
    # the quadratic fit weighs with max(W, 0), and the quartic is negative for
    # 1.70 < R < 2: give random clouds enough positive-weight neighbours
    h = h * (2.0 if d == 1 else 1.3)
    A = assemble_laplacian(x, V, h=h, kernel=kernel, laplacian=name, density=density_for(name, rho))
    assert A.format == "csr" and A.shape == (n, n)
    assert A.has_sorted_indices
    support = get_kernel(kernel).support
    r = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
    pattern = r < support * 0.5 * (h[:, None] + h[None, :])
    for i in range(n):
        cols = A.indices[A.indptr[i] : A.indptr[i + 1]]
        assert np.all(np.diff(cols) > 0)  # strictly ascending
        # the stored pattern is the neighbour pattern, the diagonal included
        np.testing.assert_array_equal(cols, np.flatnonzero(pattern[i]))
    diag = np.abs(A.diagonal())
    assert np.all(diag > 0)
    # zero row sums: constants are in the null space up to round-off
    np.testing.assert_allclose(A @ np.full(n, 2.5), 0.0, atol=1e-12 * 2.5 * diag.max())


@pytest.mark.parametrize("name", RADIAL)
@pytest.mark.parametrize("d", [1, 2, 3])
def test_radial_schemes_match_dense_reference(name: str, d: int) -> None:
    x, h, V, rho = random_cloud({1: 25, 2: 60, 3: 90}[d], d, seed=10 + d)
    A = assemble_laplacian(x, V, h=h, laplacian=name, density=density_for(name, rho))
    ref = dense_reference(x, h, V, rho, name)
    np.testing.assert_allclose(A.toarray(), ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())


def test_variable_density_is_brookshaw_over_rho_for_uniform_density() -> None:
    x, h, V, _ = random_cloud(80, 2, seed=3)
    rho = 1.7
    B = assemble_laplacian(x, V, h=h, laplacian="brookshaw")
    A = assemble_laplacian(x, V, h=h, laplacian="variable_density", density=rho)
    np.testing.assert_allclose(A.toarray(), B.toarray() / rho, rtol=1e-13, atol=1e-16)


def test_assemble_accepts_a_neighbour_list() -> None:
    x, h, V, _ = random_cloud(50, 2, seed=4)
    nl = find_neighbours(x, h)
    np.testing.assert_array_equal(
        assemble_laplacian(nl, V).toarray(), assemble_laplacian(x, V, h=h).toarray()
    )


# --- exactness on quadratics ----------------------------------------------------


def quadratic(x: np.ndarray, seed: int):
    d = x.shape[1]
    rng = np.random.default_rng(seed)
    Q = rng.normal(size=(d, d))
    Q = Q + Q.T
    u = 0.3 + x @ rng.normal(size=d) + 0.5 * np.einsum("ia,ab,ib->i", x, Q, x)
    return u, float(np.trace(Q))


def lattice_moment(d: int, h_over_dx: float, eta2: float) -> float:
    """beta = -(1/d) sum_j V_j F_ij r^2 over a full lattice neighbourhood (dx = 1)."""
    k = np.arange(-3, 4)
    offs = np.stack([a.ravel() for a in np.meshgrid(*[k] * d, indexing="ij")], axis=1)
    r = np.linalg.norm(offs, axis=1)
    r = r[(r > 0) & (r < 2 * h_over_dx)]
    h = np.full_like(r, h_over_dx)
    F = dwdr(r / h, h, d) / h * r / (r**2 + eta2 * h**2)
    return float(-(F * r**2).sum() / d)


@pytest.mark.parametrize("d", [2, 3])
def test_normalised_exact_for_quadratics_on_full_support_lattice(d: int) -> None:
    m = {2: 20, 3: 10}[d]
    dx = 1.0 / m
    x = lattice(np.zeros(d), np.ones(d), dx)
    h = 1.3 * dx
    inner = (np.minimum(x, 1 - x) > 2 * h).all(axis=1)  # full kernel support
    assert inner.sum() > 10
    u, lap = quadratic(x, seed=d)
    A = assemble_laplacian(x, dx**d, h=h, laplacian="brookshaw_normalised")
    np.testing.assert_allclose((A @ u)[inner], lap, rtol=1e-10, atol=1e-10)
    # plain brookshaw is off by exactly the lattice second moment beta (not 1)
    B = assemble_laplacian(x, dx**d, h=h, laplacian="brookshaw")
    beta = lattice_moment(d, 1.3, 0.01)
    np.testing.assert_allclose((B @ u)[inner], beta * lap, rtol=1e-10, atol=1e-10)


def test_lattice_second_moment_of_the_quartic_is_not_one() -> None:
    """The documented bias of plain brookshaw at h = 1.3 dx (2D): beta = 0.967,
    from both the lattice sum (0.978 without eta) and the eta^2 regularisation."""
    assert lattice_moment(2, 1.3, 0.01) == pytest.approx(0.967, abs=5e-4)
    assert lattice_moment(2, 1.3, 0.0) == pytest.approx(0.9775, abs=5e-4)
    assert lattice_moment(3, 1.3, 0.01) == pytest.approx(0.9347, abs=5e-4)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_consistent_exact_for_quadratics_everywhere(d: int) -> None:
    m = {1: 30, 2: 16, 3: 7}[d]
    dx = 1.0 / m
    x = jitter(lattice(np.zeros(d), np.ones(d), dx), dx, 0.5, seed=d)
    rng = np.random.default_rng(d)
    h = 1.5 * dx * rng.uniform(0.95, 1.1, x.shape[0])
    V = dx**d * rng.uniform(0.8, 1.2, x.shape[0])
    u, lap = quadratic(x, seed=5 + d)
    A = assemble_laplacian(x, V, h=h, laplacian="consistent")
    # boundary particles (truncated, one-sided supports) included
    np.testing.assert_allclose(A @ u, lap, rtol=0, atol=1e-7 * (1 + abs(lap)))


def test_radial_schemes_are_not_exact_on_disordered_particles() -> None:
    """The known inconsistency: on jittered particles brookshaw_normalised misses
    Lap u of a quadratic by O(1) at interior particles, consistent does not."""
    dx = 1.0 / 20
    x = jitter(lattice([0, 0], [1, 1], dx), dx, 0.5, seed=0)
    inner = (np.minimum(x, 1 - x) > 3 * dx).all(axis=1)
    u, lap = quadratic(x, seed=1)
    N = assemble_laplacian(x, dx * dx, h=1.5 * dx, laplacian="brookshaw_normalised")
    C = assemble_laplacian(x, dx * dx, h=1.5 * dx, laplacian="consistent")
    err_n = np.abs((N @ u)[inner] - lap).max() / abs(lap)
    err_c = np.abs((C @ u)[inner] - lap).max() / abs(lap)
    assert err_n > 0.05
    assert err_c < 1e-9


# --- left null vectors --------------------------------------------------------------


@pytest.mark.parametrize("name", LAPLACIANS.names())
def test_left_null_vector(name: str) -> None:
    x, h, V, rho = random_cloud(120, 2, seed=21)
    nl, ops = build(name, x, h, V, rho)
    A = assemble_laplacian(nl, V, laplacian=name, density=density_for(name, rho)).toarray()
    if name not in RADIAL:
        assert ops.left_null is None  # no closed form for the least-squares operator
        return
    y = ops.left_null
    # the closed forms of the module docstring, computed independently
    expected = {
        "brookshaw": lambda: V,
        "brookshaw_normalised": lambda: V * second_moment(x, h, V),
        "variable_density": lambda: V * rho,
    }[name]()
    np.testing.assert_allclose(y, expected, rtol=1e-11)
    S = y[:, None] * A
    np.testing.assert_allclose(S, S.T, rtol=0, atol=1e-12 * np.abs(S).max())
    np.testing.assert_allclose(y @ A, 0.0, atol=1e-12 * np.abs(S).max() * len(y))


# --- bad input ------------------------------------------------------------------------


def test_unknown_laplacian_lists_the_names() -> None:
    x, h, V, _ = random_cloud(20, 2, seed=0)
    with pytest.raises(UnknownNameError) as info:
        assemble_laplacian(x, V, h=h, laplacian="brookshw")
    msg = str(info.value)
    assert "brookshw" in msg
    for name in LAPLACIANS.names():
        assert name in msg
    assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)


def test_variable_density_needs_density() -> None:
    x, h, V, _ = random_cloud(20, 2, seed=0)
    with pytest.raises(InputError, match="density"):
        assemble_laplacian(x, V, h=h, laplacian="variable_density")
    with pytest.raises(InputError, match="density"):
        assemble_laplacian(x, V, h=h, laplacian="variable_density", density=-1.0)
    with pytest.raises(InputError, match="density"):
        assemble_laplacian(x, V, h=h, laplacian="variable_density", density=np.ones(3))


def test_positions_need_h() -> None:
    x, _, V, _ = random_cloud(20, 2, seed=0)
    with pytest.raises(InputError, match=r"\bh\b"):
        assemble_laplacian(x, V)


def test_bad_volume_is_named() -> None:
    x, h, _, _ = random_cloud(20, 2, seed=0)
    with pytest.raises(InputError, match="volume"):
        assemble_laplacian(x, np.full(20, np.nan), h=h)
    with pytest.raises(InputError, match="volume"):
        assemble_laplacian(x, np.ones(19), h=h)
    with pytest.raises(InputError, match="volume"):
        assemble_laplacian(x, 0.0, h=h)
