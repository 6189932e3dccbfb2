"""Verification of isph.kernels against analytic values and independent code.

Every registered kernel is tested in 1, 2 and 3 dimensions: parametrising over
``KERNELS.names()`` means a newly registered kernel is picked up at once (the
closed-form comparison then asks for a reference to be added to ``REFERENCE``).

Sign convention (the one of ``isph.neighbours``): x_ij = x_i - x_j and
grad_i W_ij = dW/dR / h * x_ij / r.  With it the first-moment identity reads
sum_j V_j x_ij (x) grad_i W_ij = -I, i.e. sum_j V_j (x_j - x_i) (x) grad_i W_ij = +I.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numba import njit
from scipy.integrate import quad
from scipy.special import j0

from isph.errors import InputError, UnknownNameError
from isph.kernels import DEFAULT_KERNEL, KERNELS, Kernel, get_kernel, kernel_value

NAMES = KERNELS.names()
DIMS = (1, 2, 3)
SURFACE = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}  # |S^(d-1)|: area of the unit sphere

kernel_and_dim = pytest.mark.parametrize(
    ("name", "dim"), [(n, d) for n in NAMES for d in DIMS], ids=lambda v: str(v)
)


def _pos(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


# ---------------------------------------------------------------------------
# Independent closed forms, coded straight from the literature (the formulas of
# the kernels.py docstring), written piecewise, not from the module's tables.
# Each returns (sigma_d, W(R)/sigma_d, dW/dR / sigma_d) for h = 1.
# ---------------------------------------------------------------------------


def _quartic(R: np.ndarray, dim: int):
    sigma = {1: 1.0, 2: 15.0 / (7.0 * math.pi), 3: 315.0 / (208.0 * math.pi)}[dim]
    inside = R < 2.0
    w = np.where(inside, 2.0 / 3.0 - 9.0 / 8.0 * R**2 + 19.0 / 24.0 * R**3 - 5.0 / 32.0 * R**4, 0.0)
    dw = np.where(inside, -9.0 / 4.0 * R + 19.0 / 8.0 * R**2 - 5.0 / 8.0 * R**3, 0.0)
    return sigma, w, dw


def _cubic_spline(R: np.ndarray, dim: int):
    sigma = {1: 2.0 / 3.0, 2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}[dim]
    w = np.select([R < 1.0, R < 2.0], [1.0 - 1.5 * R**2 + 0.75 * R**3, 0.25 * (2.0 - R) ** 3], 0.0)
    dw = np.select([R < 1.0, R < 2.0], [-3.0 * R + 2.25 * R**2, -0.75 * (2.0 - R) ** 2], 0.0)
    return sigma, w, dw


def _wendland_c2(R: np.ndarray, dim: int):
    s = 1.0 - R / 2.0
    inside = R < 2.0
    if dim == 1:
        w = np.where(inside, s**3 * (1.5 * R + 1.0), 0.0)
        dw = np.where(inside, -3.0 * R * s**2, 0.0)
        return 5.0 / 8.0, w, dw
    sigma = {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)}[dim]
    w = np.where(inside, s**4 * (2.0 * R + 1.0), 0.0)
    dw = np.where(inside, -5.0 * R * s**3, 0.0)
    return sigma, w, dw


def _quintic_spline(R: np.ndarray, dim: int):
    sigma = {1: 1.0 / 120.0, 2: 7.0 / (478.0 * math.pi), 3: 1.0 / (120.0 * math.pi)}[dim]
    a, b, c = 3.0 - R, 2.0 - R, 1.0 - R
    w = np.select(
        [R < 1.0, R < 2.0, R < 3.0],
        [a**5 - 6.0 * b**5 + 15.0 * c**5, a**5 - 6.0 * b**5, a**5],
        0.0,
    )
    dw = np.select(
        [R < 1.0, R < 2.0, R < 3.0],
        [-5.0 * (a**4 - 6.0 * b**4 + 15.0 * c**4), -5.0 * (a**4 - 6.0 * b**4), -5.0 * a**4],
        0.0,
    )
    return sigma, w, dw


REFERENCE = {
    "quartic": (2.0, _quartic),
    "cubic_spline": (2.0, _cubic_spline),
    "wendland_c2": (2.0, _wendland_c2),
    "quintic_spline": (3.0, _quintic_spline),
}

# Kernels that are not non-negative and monotone on their support, with the exact
# description of where they are not.  Liu's quartic: W/sigma = (R-2)^2 (-5/32 R^2 +
# R/6 + 1/6), dW/dR = -R (5R-9)(R-2)/8, so W changes sign at R0 = 4(2+sqrt 19)/15
# (~1.6957), has its minimum at R = 9/5 where W/sigma = -19/12000, and rises to 0 at 2.
NEGATIVE_LOBES = {
    "quartic": {
        "zero": 4.0 * (2.0 + math.sqrt(19.0)) / 15.0,
        "argmin": 9.0 / 5.0,
        "min_over_sigma": -19.0 / 12000.0,
    }
}


def _kernel(name: str) -> Kernel:
    return KERNELS.get(name)


def _bounds(K: Kernel, dim: int) -> np.ndarray:
    return K.table(dim)[0]


def _grid(dim: int, half: int) -> np.ndarray:
    """Integer lattice points in [-half, half]^dim, shape (m, dim)."""
    g = np.arange(-half, half + 1)
    return np.stack(np.meshgrid(*([g] * dim), indexing="ij"), axis=-1).reshape(-1, dim)


def test_registry_holds_the_documented_kernels():
    assert set(NAMES) >= {"quartic", "cubic_spline", "wendland_c2", "quintic_spline"}
    assert DEFAULT_KERNEL in NAMES
    for name in NAMES:
        K = get_kernel(name)
        assert K.name == name
        assert get_kernel(K) is K  # a Kernel passes through


# --------------------------------------------------------------------- integrals


@kernel_and_dim
def test_unit_integral_by_radial_quadrature(name, dim):
    K = _kernel(name)
    for h in (1.0, 0.37):
        pts = [b * h for b in _bounds(K, dim) if b < K.support]

        def integrand(r, h=h):
            return float(K.W(r, h, dim)) * SURFACE[dim] * r ** (dim - 1)

        value, err = quad(
            integrand, 0.0, K.cutoff(h), points=pts, epsabs=0, epsrel=1e-13, limit=200
        )
        assert err < 1e-10
        assert value == pytest.approx(1.0, rel=1e-9)


@kernel_and_dim
def test_unit_integral_by_fine_lattice_sum(name, dim):
    # sum_j dx^d W(|x_j - x|) on a lattice with dx = h/20 and a random offset.  By
    # Poisson summation it differs from the integral by sum_{k != 0} W^(2 pi k / dx),
    # below 2e-7 for these piecewise polynomials (C1 at least) at h/dx = 20.
    K = _kernel(name)
    h = 0.7
    dx = h / 20.0
    offset = np.random.default_rng(7).uniform(-0.5, 0.5, dim) * dx
    z = _grid(dim, int(np.ceil(K.support * 20)) + 1) * dx + offset
    total = K.W(np.linalg.norm(z, axis=1), h, dim).sum() * dx**dim
    assert total == pytest.approx(1.0, rel=1e-6)


# -------------------------------------------------------------- compact support


@kernel_and_dim
def test_compact_support(name, dim):
    K = _kernel(name)
    for h in (1e-3, 0.1, 0.3, 1.0, 1.7, 25.0):
        rc = K.cutoff(h)
        assert rc == pytest.approx(K.support * h, rel=1e-15)
        beyond = rc * np.array([1.0 + 1e-12, 1.0 + 1e-6, 1.01, 1.5, 2.0, 10.0, 1e6])
        beyond = np.concatenate([beyond, [np.nextafter(rc, np.inf)]])
        assert np.all(K.W(beyond, h, dim) == 0.0)
        assert np.all(K.dWdR(beyond, h, dim) == 0.0)
        # Exactly at r = kappa h the value is 0 when r/h rounds to kappa; it may round to
        # kappa - 1 ulp (kappa = 3), where the true value is O(ulp^3): only round-off remains.
        w0 = float(K.W(0.0, h, dim))
        at = np.array([rc])
        assert abs(float(K.W(at, h, dim)[0])) <= 1e-13 * w0
        assert abs(float(K.dWdR(at, h, dim)[0])) <= 1e-13 * w0
        if float(rc / h) >= K.support:
            assert float(K.W(at, h, dim)[0]) == 0.0
            assert float(K.dWdR(at, h, dim)[0]) == 0.0
        # just inside the support the kernel is not yet identically zero
        inside = rc * (1.0 - 1e-2)
        assert float(K.W(inside, h, dim)) != 0.0


# ------------------------------------------------------------------- derivative


@kernel_and_dim
def test_dWdR_matches_central_differences(name, dim):
    K = _kernel(name)
    eps = 1e-5
    R = np.linspace(0.0, K.support * 1.1, 2001)
    breaks = np.concatenate([_bounds(K, dim), [K.support]])
    keep = np.all(np.abs(R[:, None] - breaks[None, :]) > 3 * eps, axis=1) & (R > 3 * eps)
    R = R[keep]
    for h in (1.0, 0.25):
        fd = (K.W((R + eps) * h, h, dim) - K.W((R - eps) * h, h, dim)) / (2.0 * eps)
        exact = K.dWdR(R * h, h, dim)
        scale = np.abs(exact).max()
        # truncation eps^2 W'''/6 ~ 1e-10, cancellation 1e-16 W / eps ~ 1e-11
        np.testing.assert_allclose(fd, exact, rtol=0, atol=1e-7 * scale)


@kernel_and_dim
def test_smooth_at_the_origin(name, dim):
    K = _kernel(name)
    slope0 = float(K.dWdR(0.0, 1.0, dim))
    scale = np.abs(K.dWdR(np.linspace(0, K.support, 301), 1.0, dim)).max()
    assert abs(slope0) <= 1e-12 * scale


# ---------------------------------------------------------------------- scaling


@kernel_and_dim
def test_scaling_with_h(name, dim):
    K = _kernel(name)
    R = np.linspace(0.0, 1.2 * K.support, 517)
    for h in (0.01, 0.3, 1.0, 2.5, 40.0):
        np.testing.assert_allclose(
            K.W(R * h, h, dim), K.W(R, 1.0, dim) / h**dim, rtol=1e-13, atol=1e-14 / h**dim
        )
        np.testing.assert_allclose(
            K.dWdR(R * h, h, dim), K.dWdR(R, 1.0, dim) / h**dim, rtol=1e-13, atol=1e-14 / h**dim
        )
    # per-particle h arrays broadcast element-wise
    hs = np.array([0.2, 0.5, 1.0, 3.0])
    r = np.array([0.1, 0.7, 1.0, 4.0])
    expect = [float(K.W(ri, hi, dim)) for ri, hi in zip(r, hs, strict=True)]
    np.testing.assert_allclose(K.W(r, hs, dim), expect, rtol=1e-15)


# ---------------------------------------------------------- sign and monotonicity


@kernel_and_dim
def test_positive_peak_and_monotone_profile(name, dim):
    K = _kernel(name)
    R = np.linspace(0.0, K.support, 20001)
    W = K.W(R, 1.0, dim)
    dW = K.dWdR(R, 1.0, dim)
    w0 = W[0]
    assert w0 > 0.0
    assert W.max() == w0
    noise = 1e-13 * w0  # round-off of the monomial evaluation
    lobe = NEGATIVE_LOBES.get(name)
    if lobe is None:
        assert np.all(W >= -noise)
        assert np.all(np.diff(W) <= noise)
        assert np.all(dW <= noise)
        return
    sigma = K.sigma[dim]
    r0, rmin = lobe["zero"], lobe["argmin"]
    # positive before the zero, negative between it and the support radius
    assert np.all(W[R < r0 - 1e-9] > 0.0)
    neg = (R > r0 + 1e-9) & (R < K.support - 1e-3)
    assert np.all(W[neg] < 0.0)
    assert abs(float(K.W(r0, 1.0, dim))) <= noise
    # decreasing up to the minimum, increasing after it
    assert np.all(dW[(R > 1e-9) & (R < rmin - 1e-9)] < 0.0)
    assert np.all(dW[(R > rmin + 1e-9) & (R < K.support - 1e-9)] > 0.0)
    assert abs(float(K.dWdR(rmin, 1.0, dim))) <= noise
    wmin = float(K.W(rmin, 1.0, dim))
    assert wmin == pytest.approx(sigma * lobe["min_over_sigma"], rel=1e-10)
    assert W.min() == pytest.approx(wmin, rel=1e-6)
    # the lobe is tiny: -19/8000 of the peak for Liu's quartic
    assert -wmin / w0 < 2.5e-3


# ------------------------------------------------------ independent closed forms


@kernel_and_dim
def test_matches_closed_form_reference(name, dim):
    if name not in REFERENCE:
        pytest.fail(f"kernel {name!r} has no independent closed-form reference in REFERENCE")
    support, formula = REFERENCE[name]
    K = _kernel(name)
    assert K.support == support
    rng = np.random.default_rng(11)
    R = np.concatenate(
        [
            np.linspace(0.0, 1.1 * support, 1001),
            rng.uniform(0.0, 1.1 * support, 1000),
            [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0],
        ]
    )
    for h in (1.0, 0.3, 2.0):
        sigma, w, dw = formula(R, dim)
        assert K.sigma[dim] == pytest.approx(sigma, rel=1e-15)
        peak = sigma / h**dim * abs(float(formula(np.array([0.0]), dim)[1][0]))
        np.testing.assert_allclose(
            K.W(R * h, h, dim), sigma * w / h**dim, rtol=1e-12, atol=1e-13 * peak
        )
        np.testing.assert_allclose(
            K.dWdR(R * h, h, dim), sigma * dw / h**dim, rtol=1e-12, atol=1e-13 * peak
        )


# ----------------------------------------------------------- lattice properties
#
# On an infinite lattice of spacing dx (volume V = dx^d per particle) Poisson
# summation gives, exactly,
#     sum_j V W(x_ij)                   = sum_{k in Z^d} W^(w_k),             w_k = 2 pi k / dx
#     sum_j V x_ij (x) grad W(x_ij)     = -sum_k [I W^(|w_k|) + k^ k^ |w| W^'(|w|)],
# with W^ the d-dimensional radial Fourier transform (W^(0) = 1).  The deviation from
# 1 and -I is therefore pure aliasing, fixed by W^ at the reciprocal lattice.  We
# compute that prediction (truncated at |k|_inf <= KMAX) with Gauss-Legendre
# quadrature and check the lattice sums reproduce it within 10% of the deviation
# (+1e-6 for the truncation), and bound the deviation itself: with h >= 1.3 dx it is
# below 1.5e-2 (partition of unity; worst: Wendland C2 in 2D, 1.05e-2) and 6e-2
# (first moment; worst: Liu's quartic in 3D, 5.7e-2) for the 2h-support kernels, and
# below 3e-4 and 2e-3 for the quintic spline, whose 3h support spans more particles.

_GL_X, _GL_W = np.polynomial.legendre.leggauss(400)
KMAX = {1: 50, 2: 20, 3: 10}
PU_BOUND = {"quintic_spline": 3e-4}
MOMENT_BOUND = {"quintic_spline": 2e-3}
PU_BOUND_DEFAULT = 1.5e-2
MOMENT_BOUND_DEFAULT = 6e-2


def _radial_transform(f, omega: np.ndarray, dim: int, breaks) -> np.ndarray:
    """d-dimensional Fourier transform of the radial function f at frequencies omega."""
    omega = np.asarray(omega, dtype=np.float64)[:, None]
    total = np.zeros(omega.shape[0])
    for a, b in itertools.pairwise(breaks):
        r = 0.5 * (b - a) * _GL_X + 0.5 * (a + b)
        wq = 0.5 * (b - a) * _GL_W
        x = omega * r
        if dim == 1:
            basis = 2.0 * np.cos(x)
        elif dim == 2:
            basis = 2.0 * math.pi * j0(x) * r
        else:
            basis = 4.0 * math.pi * np.sinc(x / math.pi) * r * r
        total += (basis * f(r) * wq).sum(axis=1)
    return total


def _poisson_prediction(K: Kernel, dim: int, h: float, dx: float):
    """Lattice sums predicted from the reciprocal lattice: (sum V W, sum V x_ij (x) grad W)."""
    breaks = sorted({0.0, *(float(b) * h for b in _bounds(K, dim)), K.support * h})
    k = _grid(dim, KMAX[dim])
    k2 = (k**2).sum(axis=1)
    uniq, inv = np.unique(k2, return_inverse=True)
    omega = 2.0 * math.pi * np.sqrt(uniq) / dx
    w_hat = _radial_transform(lambda r: K.W(r, h, dim), omega, dim, breaks)
    # |w| W^'(|w|) = -d W^ - F[r W'(r)], from F[z . grad W] = -(d W^ + |w| W^')
    rw_hat = _radial_transform(lambda r: r * K.dWdR(r, h, dim) / h, omega, dim, breaks)
    w_dw_hat = (-dim * w_hat - rw_hat)[inv]
    khat = k / np.sqrt(np.maximum(k2, 1))[:, None]
    pu = w_hat[inv].sum()
    moment = -(np.eye(dim) * pu + np.einsum("ka,kb,k->ab", khat, khat, w_dw_hat))
    return pu, moment


def _lattice_sums(K: Kernel, dim: int, h: float, dx: float):
    """Sums over a finite lattice around its central particle i (all of its support)."""
    half = int(np.ceil(K.support * h / dx)) + 2
    origin = np.random.default_rng(3).uniform(-1.0, 1.0, dim)
    g = origin + dx * np.arange(-half, half + 1)[:, None]  # per axis coordinates
    x = np.stack(np.meshgrid(*[g[:, a] for a in range(dim)], indexing="ij"), -1).reshape(-1, dim)
    i = len(x) // 2  # the centre: the lattice extends beyond its support on every side
    xij = x[i] - x
    r = np.linalg.norm(xij, axis=1)
    V = dx**dim
    W = K.W(r, h, dim)
    safe = np.where(r > 0, r, 1.0)
    grad = np.where(r[:, None] > 0, (K.dWdR(r, h, dim) / h / safe)[:, None] * xij, 0.0)
    assert np.count_nonzero(W) > 1 and r.max() > K.support * h + dx
    moment = V * np.einsum("ja,jb->ab", xij, grad)
    return V * W.sum(), V * grad.sum(axis=0), V * np.abs(grad).sum(), moment


@kernel_and_dim
@pytest.mark.parametrize("h_over_dx", [1.3, 1.5])
def test_partition_of_unity_on_lattice(name, dim, h_over_dx):
    K = _kernel(name)
    dx = 0.1
    h = h_over_dx * dx
    total, _, _, _ = _lattice_sums(K, dim, h, dx)
    predicted, _ = _poisson_prediction(K, dim, h, dx)
    assert abs(total - predicted) <= 0.1 * abs(predicted - 1.0) + 1e-6
    assert abs(total - 1.0) <= PU_BOUND.get(name, PU_BOUND_DEFAULT)


@kernel_and_dim
@pytest.mark.parametrize("h_over_dx", [1.3, 1.5])
def test_zero_gradient_sum_at_interior_particle(name, dim, h_over_dx):
    K = _kernel(name)
    dx = 0.1
    _, gsum, gabs, _ = _lattice_sums(K, dim, h_over_dx * dx, dx)
    assert gabs > 1.0  # the terms are O(1/h): the cancellation is real
    assert np.abs(gsum).max() <= 1e-13 * gabs


@kernel_and_dim
@pytest.mark.parametrize("h_over_dx", [1.3, 1.5])
def test_first_moment_on_lattice(name, dim, h_over_dx):
    K = _kernel(name)
    dx = 0.1
    h = h_over_dx * dx
    _, _, _, moment = _lattice_sums(K, dim, h, dx)
    _, predicted = _poisson_prediction(K, dim, h, dx)
    eye = np.eye(dim)
    deviation = np.abs(predicted + eye).max()
    assert np.abs(moment - predicted).max() <= 0.1 * deviation + 1e-6
    assert np.abs(moment + eye).max() <= MOMENT_BOUND.get(name, MOMENT_BOUND_DEFAULT)
    # the moment is symmetric and, on a cubic lattice, isotropic: off-diagonals vanish
    np.testing.assert_allclose(moment, moment.T, atol=1e-13)
    np.testing.assert_allclose(moment - np.diag(np.diag(moment)), 0.0, atol=1e-13)
    # the same identity with x_j - x_i reads +I
    np.testing.assert_allclose(-moment, eye, atol=MOMENT_BOUND.get(name, MOMENT_BOUND_DEFAULT))


# -------------------------------------------------------------- numba evaluator


@njit
def _evaluate_many(q, bounds, coeffs):
    out = np.empty_like(q)
    for i in range(q.shape[0]):
        out[i] = kernel_value(q[i], bounds, coeffs)
    return out


@kernel_and_dim
def test_numba_evaluator_matches_numpy(name, dim):
    K = _kernel(name)
    bounds, w, dw = K.table(dim)
    rng = np.random.default_rng(5)
    q = np.concatenate([rng.uniform(0.0, 1.2 * K.support, 2000), bounds, [0.0, K.support]])
    scale = float(K.W(0.0, 1.0, dim))
    tol = {"rtol": 1e-13, "atol": 1e-14 * scale}
    np.testing.assert_allclose(_evaluate_many(q, bounds, w), K.W(q, 1.0, dim), **tol)
    np.testing.assert_allclose(_evaluate_many(q, bounds, dw), K.dWdR(q, 1.0, dim), **tol)
    # the dispatcher called from Python agrees too
    direct = [kernel_value(float(qi), bounds, w) for qi in q[:20]]
    np.testing.assert_allclose(direct, K.W(q[:20], 1.0, dim), **tol)
    # and the packed table is zero from the support radius on
    assert kernel_value(float(K.support), bounds, w) == 0.0
    assert kernel_value(float(K.support) * 1.5, bounds, dw) == 0.0


# --------------------------------------------------------------------- errors


def test_unknown_kernel_name_lists_valid_names():
    with pytest.raises(UnknownNameError) as info:
        get_kernel("gaussian_typo")
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, InputError)
    message = str(err)
    assert "gaussian_typo" in message
    for name in NAMES:
        assert name in message
    with pytest.raises(ValueError, match="quartic"):
        get_kernel(None)  # type: ignore[arg-type]


@pytest.mark.parametrize("dim", [0, 4])
def test_bad_dimension_is_rejected(dim):
    K = get_kernel(DEFAULT_KERNEL)
    with pytest.raises(ValueError, match="dim"):
        K.W(np.array([0.5]), 1.0, dim)
    with pytest.raises(ValueError, match="dim"):
        K.table(dim)
