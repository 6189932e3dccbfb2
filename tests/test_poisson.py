"""solve_poisson end to end: direct-solve cross-checks, convergence orders, error bounds.

References: ``scipy.sparse.linalg.spsolve`` on the reported system and on
bordered systems built here; the exact solutions of the gallery problems
(manufactured solutions, the Gaussian charge in a grounded disk).  Observed
orders are least-squares slopes of log(error) against log(dx) over three
levels; the numbers quoted in comments were measured with this code (quartic
kernel, h = 1.3 dx unless stated).
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from isph.errors import InputError, NeighbourError, UnknownNameError
from isph.kernels import KERNELS
from isph.operators import corrected_gradient_weights, gradient
from isph.poisson import (
    LAPLACIANS,
    PRECONDITIONERS,
    SOLVERS,
    ConvergenceWarning,
    gallery,
    solve_poisson,
)
from isph.poisson.defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER
from isph.poisson.gallery import annulus_problem, box_problem, gaussian_charge_problem
from isph.poisson.symmetry import is_symmetric

RTOL = 1e-8


def run(problem, **kw):
    return solve_poisson(**problem.arguments(), rtol=kw.pop("rtol", RTOL), **kw)


def observed_order(make, levels, **kw) -> tuple[float, list[float]]:
    dxs, errors = [], []
    for m in levels:
        p = make(m)
        res = run(p, **kw)
        assert res.converged, res.message
        dxs.append(p.dx)
        errors.append(p.error(res.u))
    return float(np.polyfit(np.log(dxs), np.log(errors), 1)[0]), errors


def inverse_norm(A) -> float:
    """||A^{-1}||_2 from the smallest singular value (small matrices only)."""
    return 1.0 / np.linalg.svd(np.asarray(A.todense()), compute_uv=False)[-1]


def periodic_problem(m: int, disorder: str = "jittered", seed: int = 0):
    """Particles on the periodic unit square, u = sin(2 pi x) cos(2 pi y) (zero mean)."""
    p = gallery.periodic_problem(m, disorder=disorder, seed=seed)
    return p.arguments(), p.exact


def relative_error(u: np.ndarray, exact: np.ndarray) -> float:
    return float(np.linalg.norm(u - exact) / np.linalg.norm(exact))


# --- solve_poisson against an independent direct solve ---------------------------------

SYSTEMS = {
    "dirichlet-consistent": lambda: (box_problem(2, 12, disorder="jittered"), "consistent"),
    "mixed-consistent": lambda: (
        box_problem(2, 12, disorder="jittered", boundary="mixed"),
        "consistent",
    ),
    "neumann-consistent": lambda: (
        box_problem(2, 12, disorder="jittered", boundary="neumann"),
        "consistent",
    ),
    "dirichlet-brookshaw": lambda: (box_problem(2, 12, disorder="jittered"), "brookshaw"),
    "mixed-brookshaw": lambda: (
        box_problem(2, 12, disorder="jittered", boundary="mixed"),
        "brookshaw",
    ),
    "annulus-consistent": lambda: (annulus_problem(8), "consistent"),
}


def _check_against_direct(res) -> None:
    A, b, u = res.matrix, res.rhs, res.u
    assert sp.issparse(A) and A.shape == (u.size, u.size)
    r = np.linalg.norm(b - A @ u)
    reference = np.linalg.norm(b[~res.dirichlet])  # the Dirichlet rows' values are not data
    assert res.residual_norm == pytest.approx(r / reference, rel=1e-9, abs=1e-300)
    assert res.converged == (res.residual_norm <= RTOL)
    assert res.converged
    u_direct = spla.spsolve(A.tocsc(), b)
    # ||u - u*|| <= ||A^{-1}|| ||b - A u||, plus room for the direct solve's round-off
    bound = 1.01 * inverse_norm(A) * r + 1e-12 * np.linalg.norm(u_direct)
    assert np.linalg.norm(u - u_direct) <= bound


@pytest.mark.parametrize("case", SYSTEMS)
def test_solution_matches_direct_solve_of_the_reported_system(case: str) -> None:
    problem, laplacian = SYSTEMS[case]()
    res = run(problem, laplacian=laplacian)
    _check_against_direct(res)
    assert (res.compatibility_defect is not None) == problem.floating
    t = res.timings
    parts = ("neighbours", "assembly", "preconditioner", "solve")
    assert set(t) == {*parts, "total"}
    assert all(t[k] >= 0 for k in t)
    assert sum(t[k] for k in parts) <= 1.1 * t["total"]
    assert res.laplacian == laplacian and res.method == DEFAULT_METHOD
    assert res.preconditioner == DEFAULT_PRECONDITIONER
    if not problem.floating:  # floating problems add the second solve's iterations
        assert res.iterations == len(res.residuals) - 1


@pytest.mark.parametrize(
    ("laplacian", "disorder", "m", "measured"),
    [
        ("brookshaw", "jittered", 12, 0.194),  # closed-form shift, y = V
        ("brookshaw_normalised", "lattice", 24, 1.80e-2),  # closed-form shift, y = V beta
        ("consistent", "jittered", 24, 1.98e-2),  # shift from the second solve
    ],
)
def test_periodic_floating_problem_matches_direct_solve(
    laplacian: str, disorder: str, m: int, measured: float
) -> None:
    kw, u_exact = periodic_problem(m, disorder)
    res = solve_poisson(**kw, laplacian=laplacian, rtol=RTOL)
    _check_against_direct(res)
    assert relative_error(res.u, u_exact) < 1.5 * measured
    assert 0 <= res.compatibility_defect < 1e-2  # sin cos has zero mean: only discretisation
    V = kw["volume"]
    assert abs(np.sum(V * res.u)) < 1e-12 * np.sum(V * np.abs(res.u))


@pytest.mark.parametrize(
    ("laplacian", "disorder"), [("brookshaw_normalised", "lattice"), ("consistent", "jittered")]
)
def test_periodic_convergence(laplacian: str, disorder: str) -> None:
    """Floating problems converge like anchored ones.  Measured: normalised on
    the lattice 7.4e-2, 1.8e-2, 4.5e-3 (order 2.02); consistent on jittered
    particles 8.5e-2, 2.0e-2, 4.9e-3 (order 2.06).  Plain brookshaw stalls
    near 1/beta - 1 = 3.4% (11%, 5.3%, 3.9% on the lattice)."""
    levels = (12, 24, 48)
    errors = []
    for m in levels:
        kw, u_exact = periodic_problem(m, disorder)
        res = solve_poisson(**kw, laplacian=laplacian, rtol=RTOL)
        assert res.converged
        errors.append(relative_error(res.u, u_exact))
    order = -np.polyfit(np.log(levels), np.log(errors), 1)[0]
    assert order > 1.7, (order, errors)


def test_not_converged_is_reported_not_raised() -> None:
    p = box_problem(2, 16, disorder="jittered")
    with pytest.warns(ConvergenceWarning):
        res = run(p, laplacian="consistent", maxiter=3, preconditioner="none")
    assert not res.converged
    assert res.iterations == 3
    assert res.residual_norm > RTOL
    assert res.residual_norm == pytest.approx(
        np.linalg.norm(res.rhs - res.matrix @ res.u) / np.linalg.norm(res.rhs[~res.dirichlet]),
        rel=1e-9,
    )
    assert np.isfinite(res.u).all()


# --- convergence under refinement --------------------------------------------------------

LEVELS_2D = (16, 32, 64)


@pytest.mark.parametrize(
    ("make", "levels", "laplacian", "minimum"),
    [
        # measured 1.93 (errors 1.0e-3, 2.7e-4, 6.9e-5)
        pytest.param(
            lambda m: box_problem(2, m, support="full"), LEVELS_2D, "brookshaw_normalised", 1.7,
            id="normalised-full-lattice-2d",
        ),
        # measured 1.75 (2.7e-3, 1.3e-3, 7.9e-4); 1.73 then 1.79 between successive levels
        pytest.param(
            lambda m: box_problem(3, m, support="full"), (8, 12, 16), "brookshaw_normalised", 1.7,
            id="normalised-full-lattice-3d",
        ),
        # measured 1.96 (1.2e-3, 3.1e-4, 7.8e-5)
        pytest.param(
            lambda m: box_problem(2, m, disorder="jittered"), LEVELS_2D, "consistent", 1.7,
            id="consistent-jittered-dirichlet-2d",
        ),
        # measured 2.04 (2.6e-3, 6.4e-4, 1.5e-4)
        pytest.param(
            lambda m: box_problem(2, m, disorder="jittered", boundary="mixed"), LEVELS_2D,
            "consistent", 1.7, id="consistent-jittered-mixed-2d",
        ),
        # measured 2.01 (5.8e-3, 1.5e-3, 3.6e-4)
        pytest.param(
            lambda m: box_problem(2, m, disorder="jittered", boundary="neumann"), LEVELS_2D,
            "consistent", 1.7, id="consistent-jittered-neumann-2d",
        ),
        # measured 2.01 (4.7e-3, 1.2e-3, 2.9e-4): Neumann inside, Dirichlet outside
        pytest.param(
            annulus_problem, LEVELS_2D, "consistent", 1.7, id="consistent-jittered-annulus",
        ),
        # measured 1.95 (1.4e-3, 3.5e-4, 9.1e-5)
        pytest.param(
            lambda m: box_problem(1, m, disorder="jittered", boundary="neumann"), (32, 64, 128),
            "consistent", 1.7, id="consistent-jittered-neumann-1d",
        ),
        # measured 1.99 (2.4e-2, 8.8e-3, 4.4e-3)
        pytest.param(
            lambda m: box_problem(3, m, disorder="jittered", boundary="mixed"), (6, 10, 14),
            "consistent", 1.7, id="consistent-jittered-mixed-3d",
        ),
    ],
)  # fmt: skip
def test_second_order_convergence(make, levels, laplacian: str, minimum: float) -> None:
    order, errors = observed_order(make, levels, laplacian=laplacian)
    assert order > minimum, (order, errors)
    assert errors[0] > errors[1] > errors[2]


def test_brookshaw_fails_on_jittered_particles_with_surface_boundary() -> None:
    """The known failure: inconsistent on disordered particles and where the
    support is truncated.  Measured order 0.42 (3.1e-2, 2.0e-2, 1.7e-2)."""
    order, errors = observed_order(
        lambda m: box_problem(2, m, disorder="jittered"), LEVELS_2D, laplacian="brookshaw"
    )
    assert order < 1.0, (order, errors)
    assert errors[-1] > 1e-2  # an O(1%) error remains at 4225 particles


@pytest.mark.parametrize(("dim", "levels"), [(2, LEVELS_2D), (3, (8, 12, 16))])
def test_plain_brookshaw_on_full_support_lattice_does_not_converge(dim: int, levels) -> None:
    """Its lattice second moment at h = 1.3 dx is beta = 0.967 (2D) / 0.935 (3D),
    not 1 (see test_laplacian): a resolution-independent bias.  Measured errors
    9.2e-3, 9.0e-3, 9.1e-3 (2D, order 0.01) and 1.4e-2 at every 3D level (order
    0.07), while the normalised form converges at second order on the same
    particles."""
    make = functools.partial(box_problem, dim, support="full")
    order, errors = observed_order(make, levels, laplacian="brookshaw")
    assert order < 0.5, (order, errors)
    assert min(errors) > 5e-3
    finest = make(levels[-1])
    normalised = finest.error(run(finest, laplacian="brookshaw_normalised").u)
    assert errors[-1] > 10 * normalised


# --- errors of the gallery problems ----------------------------------------------------------

# (problem, laplacian, measured relative L2 error); bound = 1.5 x measured
GALLERY = {
    "box2d-lattice-dirichlet": (lambda: box_problem(2, 24), "consistent", 4.8e-4),
    "box2d-lattice-neumann": (lambda: box_problem(2, 24, boundary="neumann"), "consistent", 2.4e-3),
    "box2d-jittered-dirichlet": (
        lambda: box_problem(2, 24, disorder="jittered"), "consistent", 5.4e-4,
    ),
    "box2d-jittered-mixed": (
        lambda: box_problem(2, 24, disorder="jittered", boundary="mixed"), "consistent", 1.1e-3,
    ),
    "box2d-jittered-neumann": (
        lambda: box_problem(2, 24, disorder="jittered", boundary="neumann"), "consistent", 2.6e-3,
    ),
    "box3d-random-dirichlet": (
        lambda: box_problem(3, 8, disorder="random"), "consistent", 3.6e-3,
    ),
    "box3d-jittered-dirichlet": (
        lambda: box_problem(3, 8, disorder="jittered"), "consistent", 3.8e-3,
    ),
    "box3d-jittered-neumann": (
        lambda: box_problem(3, 8, disorder="jittered", boundary="neumann"), "consistent", 2.5e-2,
    ),
    "box2d-full-lattice-normalised": (
        lambda: box_problem(2, 24, support="full"), "brookshaw_normalised", 4.6e-4,
    ),
    "box2d-full-lattice-brookshaw": (
        lambda: box_problem(2, 24, support="full"), "brookshaw", 9.0e-3,
    ),
    "annulus-neumann-dirichlet": (lambda: annulus_problem(24), "consistent", 2.1e-3),
    "annulus-dirichlet-neumann": (
        lambda: annulus_problem(24, inner="dirichlet", outer="neumann"), "consistent", 3.7e-3,
    ),
    "annulus-neumann-neumann": (
        lambda: annulus_problem(24, outer="neumann"), "consistent", 3.1e-3,
    ),
    "disk-dirichlet": (lambda: annulus_problem(24, r_in=0.0), "consistent", 1.7e-3),
    "gaussian-charge": (lambda: gaussian_charge_problem(24), "consistent", 2.5e-3),
}  # fmt: skip


@pytest.mark.parametrize("name", GALLERY)
def test_gallery_errors_within_measured_bounds(name: str) -> None:
    make, laplacian, measured = GALLERY[name]
    p = make()
    res = run(p, laplacian=laplacian)
    assert res.converged, res.message
    assert p.error(res.u) < 1.5 * measured, p.error(res.u)


def test_gaussian_charge_potential_and_field() -> None:
    """Electrostatics in a grounded disk, m = 32 (3297 particles), consistent
    Laplacian.  Measured: potential 1.49e-3 (relative L2); E on 0.2 < r < 0.8 from
    ``res.gradient()`` (the scheme's own least-squares gradient) 1.69e-3 (7.3e-3,
    1.7e-3, 4.3e-4 at m = 16, 32, 64), from the Bonet-Lok corrected SPH gradient
    7.7e-3 (first order: 1.8e-2, 7.7e-3, 3.5e-3)."""
    p = gaussian_charge_problem(32)
    res = run(p, laplacian="consistent")
    assert res.converged
    assert p.error(res.u) < 1.5 * 1.49e-3
    E_exact = p.info["electric_field"]
    r = np.linalg.norm(p.points, axis=1)
    away = (r > 0.2) & (r < 0.8)

    def field_error(E: np.ndarray) -> float:
        return float(np.linalg.norm(E[away] - E_exact[away]) / np.linalg.norm(E_exact[away]))

    E = -res.gradient()
    assert field_error(E) < 1.5 * 1.69e-3, field_error(E)
    bonet_lok = -gradient(
        res.neighbours, corrected_gradient_weights(res.neighbours, p.volume), res.u
    )
    assert field_error(bonet_lok) < 1.5 * 7.7e-3, field_error(bonet_lok)
    # E points outwards (positive charge) wherever it is resolved
    radial = np.einsum("ia,ia->i", E[away], p.points[away]) / r[away]
    assert np.all(radial > 0)


# --- every method x every preconditioner -------------------------------------------------


@functools.cache
def consistent_case(boundary: str):
    """A small non-symmetric problem and its independent reference solution.

    Dirichlet: spsolve of the reported (non-singular) system.  Neumann
    (floating): the bordered system [[A, c], [V^T, 0]] [u; lambda] = [b; 0]
    with A, b, c assembled here, i.e. A u = b - lambda c, zero V-weighted mean.
    """
    p = box_problem(2, 12, disorder="jittered", boundary=boundary)
    ref = run(p, laplacian="consistent", preconditioner="ilu")
    if boundary == "dirichlet":
        A = ref.matrix.tocsc()
        return p, A, ref.rhs, spla.spsolve(A, ref.rhs)
    from isph.kernels import get_kernel
    from isph.poisson.boundary import assemble_system, parse_boundary

    nl = ref.neighbours
    bc = parse_boundary(p.n, 2, neumann=p.neumann)
    V = np.full(p.n, p.volume)
    ops = LAPLACIANS.get("consistent").build(nl, V, None, get_kernel("quartic"), bc)
    A, b = assemble_system(nl, ops, bc, p.f)
    c = np.ones(p.n)  # all rows carry f (f_coef = 1 on Neumann rows)
    K = sp.bmat([[A, c[:, None]], [V[None, :], None]], format="csc")
    sol = spla.spsolve(K, np.append(b, 0.0))
    return p, K, np.append(b, 0.0), sol[:-1]


@pytest.mark.parametrize("pc", PRECONDITIONERS.names())
@pytest.mark.parametrize("method", SOLVERS.names())
@pytest.mark.parametrize("boundary", ["dirichlet", "neumann"])
def test_method_preconditioner_combinations_agree(boundary: str, method: str, pc: str) -> None:
    p, K, rhs, u_ref = consistent_case(boundary)
    if method == "cg" or pc == "ic":  # both need a symmetric matrix
        with pytest.raises(InputError, match="symmetric"):
            run(p, laplacian="consistent", method=method, preconditioner=pc)
        return
    res = run(p, laplacian="consistent", method=method, preconditioner=pc)
    assert res.converged, res.message
    if boundary == "dirichlet":
        resid = rhs - K @ res.u
    else:  # best lambda for this u, then the bordered residual
        Au = K[:-1, :-1] @ res.u
        lam = np.mean(rhs[:-1] - Au)
        resid = rhs - K @ np.append(res.u, lam)
    bound = 1.01 * inverse_norm(K) * np.linalg.norm(resid) + 1e-12 * np.linalg.norm(u_ref)
    assert np.linalg.norm(res.u - u_ref) <= bound
    # and that bound is itself tight: rtol-level agreement
    assert np.abs(res.u - u_ref).max() < 1e-6 * np.abs(u_ref).max()


SYMMETRIC_COMBOS = sorted(
    {("cg", pc) for pc in PRECONDITIONERS.names()} | {(m, "ic") for m in SOLVERS.names()}
)


@functools.cache
def symmetric_case():
    p = box_problem(2, 12, disorder="jittered")
    ref = run(p, laplacian="brookshaw", preconditioner="ilu")
    assert is_symmetric(ref.matrix)  # uniform V: a_ij = -2 V F_ij, Dirichlet eliminated
    return p, spla.spsolve(ref.matrix.tocsc(), ref.rhs)


@pytest.mark.parametrize(("method", "pc"), SYMMETRIC_COMBOS)
def test_cg_and_ic_accept_symmetric_brookshaw_dirichlet(method: str, pc: str) -> None:
    p, u_ref = symmetric_case()
    res = run(p, laplacian="brookshaw", method=method, preconditioner=pc)
    assert res.converged, res.message
    assert np.abs(res.u - u_ref).max() < 1e-6 * np.abs(u_ref).max()


def test_cg_refuses_brookshaw_with_variable_volume() -> None:
    p = box_problem(2, 8, disorder="jittered")
    V = p.volume * np.random.default_rng(0).uniform(0.8, 1.2, p.n)
    kw = p.arguments() | dict(volume=V)
    with pytest.raises(InputError, match="method='cg'"):
        solve_poisson(**kw, laplacian="brookshaw", method="cg")
    with pytest.raises(InputError, match="preconditioner='ic'"):
        solve_poisson(**kw, laplacian="brookshaw", preconditioner="ic")


# --- warm start -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case", ["dirichlet-consistent", "mixed-consistent", "dirichlet-brookshaw", "periodic"]
)
def test_warm_start_from_the_discrete_solution_needs_no_iteration(case: str) -> None:
    if case == "periodic":  # floating, closed-form compatibility shift
        kw, _ = periodic_problem(12)
        kw["laplacian"] = "brookshaw"
    else:
        problem, laplacian = SYSTEMS[case]()
        kw = problem.arguments() | dict(laplacian=laplacian)
    first = solve_poisson(**kw, rtol=RTOL)
    exact = spla.spsolve(first.matrix.tocsc(), first.rhs)
    warm = solve_poisson(**kw, rtol=RTOL, x0=exact)
    assert warm.iterations == 0
    assert warm.converged
    # (on the floating problem the zero-mean gauge may move u by a constant ~1e-11)
    np.testing.assert_allclose(warm.u, exact, rtol=0, atol=1e-9 * np.abs(exact).max())


# --- bad input -------------------------------------------------------------------------------


def small_problem():
    p = box_problem(2, 6, disorder="jittered", boundary="mixed")
    return p.arguments()


def _with(kw: dict, name: str, index, value) -> dict:
    arr = np.array(kw[name], dtype=float, copy=True)
    if arr.ndim == 0:
        arr = np.full(kw["points"].shape[0], float(arr))
    arr[index] = value
    return kw | {name: arr}


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(("name", "index"), [("points", (4, 1)), ("f", 3), ("volume", 7), ("h", 2)])
def test_non_finite_input_names_the_argument(name: str, index, value: float) -> None:
    kw = _with(small_problem(), name, index, value)
    with pytest.raises(InputError, match=rf"^{name} contains a non-finite value"):
        solve_poisson(**kw)


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (dict(f=np.ones(5)), r"^f must"),
        (dict(volume=np.ones((3, 2))), r"^volume must"),
        (dict(h=np.ones(4)), r"^h must"),
        (dict(points=np.zeros((10, 4))), r"^points must"),
        (dict(points=np.zeros((0, 2))), r"^points must"),
        (dict(x0=np.ones(3)), r"^x0 must"),
        (dict(density=np.ones(2)), r"^density must"),
    ],
)
def test_shape_mismatch_names_the_argument(change: dict, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        solve_poisson(**(small_problem() | change))


@pytest.mark.parametrize("h", [0.0, -0.1])
def test_non_positive_h_or_volume(h: float) -> None:
    kw = small_problem()
    with pytest.raises(InputError, match=r"^h must be > 0"):
        solve_poisson(**(kw | dict(h=h)))
    with pytest.raises(InputError, match=r"h\[5\]"):
        solve_poisson(**_with(kw, "h", 5, h))
    with pytest.raises(InputError, match=r"^volume must be > 0"):
        solve_poisson(**(kw | dict(volume=h)))


@pytest.mark.parametrize(
    ("argument", "registry"),
    [("kernel", KERNELS), ("laplacian", LAPLACIANS), ("method", SOLVERS),
     ("preconditioner", PRECONDITIONERS)],
)  # fmt: skip
def test_unknown_names_list_the_valid_ones(argument: str, registry) -> None:
    with pytest.raises(UnknownNameError) as info:
        solve_poisson(**small_problem(), **{argument: "no-such-name"})
    msg = str(info.value)
    assert argument in msg and "no-such-name" in msg
    assert all(name in msg for name in registry.names())
    assert isinstance(info.value, ValueError)


def test_variable_density_without_density() -> None:
    with pytest.raises(InputError, match="density"):
        solve_poisson(**small_problem(), laplacian="variable_density")


def test_particle_without_neighbour_is_named() -> None:
    kw = small_problem()
    pts = kw["points"].copy()
    pts[9] = [30.0, 30.0]
    with pytest.raises(NeighbourError, match=r"particle 9 without a neighbour") as info:
        solve_poisson(**(kw | dict(points=pts)))
    assert info.value.particles == (9,)


@pytest.mark.parametrize(
    ("laplacian", "with_neumann"),
    [
        ("brookshaw", False),
        ("brookshaw_normalised", False),
        ("brookshaw", True),
        ("consistent", False),
        ("consistent", True),
    ],
)
def test_dirichlet_particle_needs_no_neighbour(laplacian: str, with_neumann: bool) -> None:
    """A Dirichlet particle's row is u_i = g_i: it needs no neighbourhood, and
    adding one far away changes nothing else."""
    p = box_problem(2, 8, boundary="mixed")
    kw = p.arguments() if with_neumann else p.arguments() | dict(neumann=None)
    if not with_neumann:  # all-Dirichlet surface instead
        kw["dirichlet"] = (p.neumann[0] | p.dirichlet[0], p.exact)
    base = solve_poisson(**kw, laplacian=laplacian, rtol=1e-12)
    dmask, dvals = kw["dirichlet"]
    extra = dict(
        points=np.vstack([p.points, [[5.0, 5.0]]]),
        f=np.append(p.f, 0.0),
        dirichlet=(np.append(dmask, True), np.append(dvals, 2.5)),
    )
    if with_neumann:
        mask, normals, values = kw["neumann"]
        extra["neumann"] = (
            np.append(mask, False),
            np.vstack([normals, [0.0, 0.0]]),
            np.append(values, 0),
        )
    res = solve_poisson(**(kw | extra), laplacian=laplacian, rtol=1e-12)
    assert res.u[-1] == pytest.approx(2.5, abs=1e-12)
    np.testing.assert_allclose(res.u[:-1], base.u, rtol=0, atol=1e-9)


def test_non_unit_neumann_normal_is_named() -> None:
    kw = small_problem()
    mask, normals, values = kw["neumann"]
    k = int(np.flatnonzero(mask)[2])
    normals = normals.copy()
    normals[k] *= 1.1
    with pytest.raises(InputError, match=rf"unit length.*particle {k}\b"):
        solve_poisson(**(kw | dict(neumann=(mask, normals, values))))


def test_bad_solver_settings() -> None:
    kw = small_problem()
    for change in (dict(rtol=np.nan), dict(rtol=2.0), dict(maxiter=0), dict(rtol=0.0)):
        with pytest.raises(InputError):
            solve_poisson(**kw, **change)


# --- property test: any input either solves to finite values or is refused clearly ------------


@st.composite
def poisson_inputs(draw):
    n = draw(st.integers(5, 80))
    d = draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = rng.random((n, d)) * draw(st.sampled_from([1.0, 1e-3, 1e3]))
    scale = np.ptp(x, axis=0).max() or 1.0
    h_base = scale * draw(st.floats(0.02, 1.0))
    h = h_base * rng.uniform(0.5, 1.5, n) if draw(st.booleans()) else h_base
    volume = (scale**d / n) * rng.uniform(0.2, 2.0, n)
    kind = rng.choice(
        3,
        size=n,
        p=draw(
            st.sampled_from(
                [(1, 0, 0), (0.6, 0.2, 0.2), (0.5, 0, 0.5), (0.7, 0.3, 0), (0, 0.5, 0.5)]
            )
        ),
    )
    normals = rng.normal(size=(n, d))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    kw = dict(
        points=x,
        f=rng.normal(size=n),
        volume=volume,
        h=h,
        dirichlet=(kind == 1, rng.normal(size=n)) if (kind == 1).any() else None,
        neumann=(kind == 2, normals, rng.normal(size=n)) if (kind == 2).any() else None,
        laplacian=draw(st.sampled_from(LAPLACIANS.names())),
        method=draw(st.sampled_from(SOLVERS.names())),
        preconditioner=draw(st.sampled_from(PRECONDITIONERS.names())),
        kernel=draw(st.sampled_from(KERNELS.names())),
    )
    if draw(st.booleans()):
        kw["density"] = rng.uniform(0.5, 2.0, n)
    return kw


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(poisson_inputs())
def test_property_finite_solution_or_clear_error(kw: dict) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = solve_poisson(**kw, rtol=RTOL)
        except ValueError as exc:  # the InputError family
            assert isinstance(exc, InputError), type(exc)
            assert str(exc)
            return
    assert np.isfinite(res.u).all()
    assert res.u.shape == (kw["points"].shape[0],)
    assert np.isfinite(res.residual_norm)
    assert res.converged == (res.residual_norm <= RTOL)
