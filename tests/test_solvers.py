"""Krylov solvers: every registered method x every registered preconditioner x a gallery.

Modelled on scipy's ``sparse/linalg/_isolve/tests/test_iterative.py``: a registry
of matrices, each with ``skip`` and ``nonconvergence`` lists, crossed with
``SOLVERS.names()`` and ``PRECONDITIONERS.names()``, so a newly registered method
is tested as soon as it exists.  References are independent: the direct solve
``scipy.sparse.linalg.spsolve`` and scipy's own Krylov implementations.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pyamg.gallery import poisson

from isph.errors import InputError, UnknownNameError
from isph.poisson import krylov
from isph.poisson.operator import CSROperator, Operator
from isph.poisson.preconditioners import PRECONDITIONERS
from isph.poisson.solvers import (
    MAX_RESTARTS,
    SOLVERS,
    ConvergenceWarning,
    is_symmetric,
    solve,
)

RTOL = 1e-8


# --- the gallery ---------------------------------------------------------------


def _dirichlet_poisson(k: int) -> sp.csr_array:
    """-Laplacian rows inside a k x k grid, identity rows on its edge, decoupled."""
    grid = np.zeros((k, k), dtype=bool)
    grid[1:-1, 1:-1] = True
    inner = sp.diags_array(grid.ravel().astype(float))
    edge = sp.diags_array((~grid).ravel().astype(float))
    return sp.csr_array(-(inner @ poisson((k, k), format="csr") @ inner) + edge)


def _convection_diffusion(k: int, c: float) -> sp.csr_array:
    """5-point diffusion plus central convection c (u_x + u_y): non-symmetric."""
    d1 = sp.diags_array([-np.ones(k - 1), np.ones(k - 1)], offsets=[-1, 1])
    eye = sp.eye_array(k)
    conv = sp.kron(eye, d1) + sp.kron(d1, eye)
    return sp.csr_array(poisson((k, k), format="csr") + 0.5 * c * conv)


def _random_diagonally_dominant(n: int, seed: int) -> sp.csr_array:
    rng = np.random.default_rng(seed)
    R = sp.random_array(
        (n, n), density=0.02, rng=rng, data_sampler=lambda size: rng.uniform(-1, 1, size)
    )
    R = sp.csr_array(R - sp.diags_array(R.diagonal()))
    return sp.csr_array(R + sp.diags_array(abs(R).sum(axis=1) + 0.5))


def _neumann_poisson(k: int) -> sp.csr_array:
    """5-point Laplacian with zero row sums (all-Neumann): singular, null space = constants."""
    L = poisson((k, k), format="csr")
    return sp.csr_array(L - sp.diags_array(np.asarray(L.sum(axis=1)).ravel()))


@dataclass(eq=False)  # hashed by identity: built once per case (functools.cache)
class Case:
    """A test matrix; `skip` / `nonconvergence` hold "method" or "method/preconditioner"."""

    name: str
    A: sp.csr_array
    skip: frozenset = frozenset()
    nonconvergence: frozenset = frozenset()

    def listed(self, which: str, method: str, pc: str) -> bool:
        entries = getattr(self, which)
        return method in entries or f"{method}/{pc}" in entries

    @functools.cached_property
    def b(self) -> np.ndarray:
        return np.random.default_rng(len(self.name)).standard_normal(self.A.shape[0])

    @functools.cached_property
    def exact(self) -> np.ndarray:
        return spla.spsolve(self.A.tocsc(), self.b)

    @functools.cached_property
    def cond(self) -> float:
        return float(np.linalg.cond(self.A.toarray()))

    @functools.cached_property
    def symmetric(self) -> bool:
        return is_symmetric(self.A)


CASES = [
    Case("poisson_spd", poisson((20, 20), format="csr")),
    Case("poisson_negative_definite", -poisson((20, 20), format="csr")),
    Case("poisson_dirichlet_rows", _dirichlet_poisson(22)),
    Case("convection_diffusion", _convection_diffusion(20, 0.8)),
    Case("random_diagonally_dominant", _random_diagonally_dominant(300, 7)),
    # GMRES(30) stagnates on the isolated eigenvalue 1e-6 without a strong preconditioner
    Case(
        "nearly_singular",
        sp.csr_array(_neumann_poisson(14) + 1e-6 * sp.eye_array(196)),
        nonconvergence=frozenset({"gmres/none", "gmres/jacobi"}),
    ),
]


@functools.cache
def _preconditioner(case: Case, pc: str):
    """Build once per (case, preconditioner); None when it refuses the matrix (tested below)."""
    try:
        return PRECONDITIONERS.get(pc)(case.A)
    except InputError:
        return None


def _scipy_iterations(method: str, A, b, M) -> int | None:
    """Iterations scipy's own `method` needs with the same M (None: no scipy twin / failure)."""
    fn = getattr(spla, method, None)
    if fn is None:
        return None
    count = [0]

    def tick(_):
        count[0] += 1

    kw = dict(rtol=RTOL, atol=0.0, callback=tick)
    if method == "qmr":  # scipy splits M into M1 (left) and M2 (right); ours is M1
        kw.update(M1=M, M2=spla.aslinearoperator(sp.eye_array(A.shape[0])), maxiter=10 * A.shape[0])
    elif method == "gmres":
        kw.update(M=M, restart=30, maxiter=A.shape[0], callback_type="pr_norm")
    else:
        kw.update(M=M, maxiter=10 * A.shape[0])
    _, info = fn(A, b, **kw)
    return count[0] if info == 0 else None


# --- the cross product ---------------------------------------------------------


@pytest.mark.parametrize("pc", PRECONDITIONERS.names())
@pytest.mark.parametrize("method", SOLVERS.names())
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_solution(case: Case, method: str, pc: str) -> None:
    if case.listed("skip", method, pc):
        pytest.skip(f"{method}/{pc} on {case.name} is listed in skip")
    M = _preconditioner(case, pc)
    if M is None:  # only ic refuses, and only non-symmetric matrices
        assert pc == "ic" and not case.symmetric
        return
    if method == "cg" and not case.symmetric:
        with pytest.raises(InputError, match="method='cg'"):
            solve(case.A, case.b, method=method, preconditioner=M)
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = solve(case.A, case.b, method=method, preconditioner=M, rtol=RTOL)
    warned = any(issubclass(w.category, ConvergenceWarning) for w in caught)
    assert warned == (not res.converged)

    A, b = case.A, case.b
    true_rel = np.linalg.norm(b - A @ res.x) / np.linalg.norm(b)
    assert np.isfinite(res.x).all()
    assert res.residual_norm == pytest.approx(true_rel, rel=1e-12, abs=1e-300)
    assert res.method == method and res.preconditioner == pc
    # history: initial residual (x0 = 0: exactly 1), then one entry per iteration
    assert len(res.residuals) == res.iterations + 1
    assert res.residuals[0] == pytest.approx(1.0, rel=1e-14)
    assert np.isfinite(res.residuals).all()
    if case.listed("nonconvergence", method, pc):
        return
    assert res.converged and res.residual_norm <= RTOL
    assert res.residuals[-1] <= RTOL
    # ||x - x*|| / ||x*|| <= cond(A) ||r|| / ||b||, with room for spsolve's own error
    err = np.linalg.norm(res.x - case.exact) / np.linalg.norm(case.exact)
    assert err <= 1.01 * case.cond * res.residual_norm + 1e3 * case.cond * np.finfo(float).eps
    ref = _scipy_iterations(method, A, b, M)
    if ref is not None:
        assert ref / 2 - 3 <= res.iterations <= 2 * ref + 3, (res.iterations, ref)


@pytest.mark.parametrize("method", SOLVERS.names())
def test_history_is_the_residual_of_each_iterate(method: str) -> None:
    """callback(xk) once per iteration; its true residual is the recorded history entry."""
    case = CASES[3] if method != "cg" else CASES[1]
    seen = []
    res = solve(
        case.A,
        case.b,
        method=method,
        preconditioner="jacobi",
        callback=lambda xk: seen.append(np.linalg.norm(case.b - case.A @ xk)),
    )
    assert len(seen) == res.iterations > 0
    true = np.array(seen) / np.linalg.norm(case.b)
    # recurrence and true residual part by round-off, growing with the largest residual seen
    gap = 1e-12 * max(1.0, res.residuals.max())
    np.testing.assert_allclose(res.residuals[1:], true, rtol=1e-6, atol=gap)


class _Counting(CSROperator):
    """A CSR operator that counts its products with A."""

    def __init__(self, A, symmetric: bool) -> None:
        super().__init__(A, symmetric)
        self.products = 0

    def matvec_into(self, x, out):
        self.products += 1
        return super().matvec_into(x, out)

    def __call__(self, x, out, beta=0.0):
        self.products += 1
        return super().__call__(x, out, beta)

    def matvec_dot(self, x, out):
        self.products += 1
        return super().matvec_dot(x, out)

    def signed_dot(self, x, out, signs):
        self.products += 1
        return super().signed_dot(x, out, signs)


@pytest.mark.parametrize("method", SOLVERS.names())
def test_a_zero_start_spends_no_product_and_the_residual_is_not_recomputed(method: str) -> None:
    """From x0 = None the first residual is b itself (one product fewer than from an
    explicit zero start, the same iterates), and the reported residual is the
    driver's last true residual ||b - A x|| / ||b|| (no product after the solve)."""
    case = CASES[3] if method != "cg" else CASES[1]
    runs = {}
    for start in (None, np.zeros(case.b.size)):
        op = _Counting(sp.csr_matrix(case.A), symmetric=method == "cg")
        runs[start is None] = (solve(op, case.b, method=method, preconditioner="jacobi",
                                     x0=start), op.products)  # fmt: skip
    (res, n0), (ref, n1) = runs[True], runs[False]
    assert n0 == n1 - 1 and res.iterations == ref.iterations
    np.testing.assert_array_equal(res.x, ref.x)
    true = np.linalg.norm(case.b - case.A @ res.x) / np.linalg.norm(case.b)
    assert res.residual_norm == pytest.approx(true, rel=1e-10, abs=1e-15)


@pytest.mark.parametrize("method", SOLVERS.names())
def test_a_start_no_nearer_than_zero_is_dropped(method: str) -> None:
    """A warm start whose residual is no smaller than ||b|| (the last step's increment
    of a noisy pressure) is dropped for zero: the same iterates as from x0 = None; a
    nearer start is kept and saves iterations."""
    case = CASES[3] if method != "cg" else CASES[1]
    zero = solve(case.A, case.b, method=method, preconditioner="jacobi")
    far = -3.0 * case.exact  # ||b - A x0|| = 4 ||b||
    dropped = solve(case.A, case.b, method=method, preconditioner="jacobi", x0=far)
    assert dropped.iterations == zero.iterations
    np.testing.assert_array_equal(dropped.x, zero.x)
    near = solve(case.A, case.b, method=method, preconditioner="jacobi", x0=0.99 * case.exact)
    assert near.converged and near.iterations < zero.iterations


@pytest.mark.parametrize("method", SOLVERS.names())
def test_exact_initial_guess_needs_no_iteration(method: str) -> None:
    case = CASES[2]
    calls = []
    res = solve(case.A, case.b, method=method, x0=case.exact, callback=calls.append)
    assert res.converged and res.iterations == 0 and calls == []
    assert len(res.residuals) == 1 and res.residuals[0] <= RTOL


@pytest.mark.parametrize("method", SOLVERS.names())
def test_maxiter_too_small_reports_and_warns(method: str) -> None:
    case = CASES[1]
    with pytest.warns(ConvergenceWarning, match=method):
        res = solve(case.A, case.b, method=method, preconditioner="none", maxiter=3)
    assert not res.converged and res.iterations == 3 and len(res.residuals) == 4
    assert np.isfinite(res.x).all() and "not converged" in res.message
    _, info, history = SOLVERS.get(method)(case.A, case.b, None, rtol=RTOL, maxiter=3)
    assert info == 3 and len(history) == 4


@pytest.mark.parametrize("method", SOLVERS.names())
def test_singular_inconsistent_system_is_reported(method: str) -> None:
    A = _neumann_poisson(10)
    b = np.random.default_rng(3).standard_normal(100)  # not orthogonal to the null space
    with pytest.warns(ConvergenceWarning):
        res = solve(A, b, method=method, preconditioner="none", maxiter=200)
    assert not res.converged and np.isfinite(res.x).all() and np.isfinite(res.residuals).all()
    # no x does better than the component of b orthogonal to range(A) = constants^perp,
    # up to the rounding of b - A x, which grows with x: GMRES drifts along the null
    # space of an inconsistent system (|x| ~ 4e8 here with numpy 2.4 / scipy 1.17)
    rounding = 4 * np.finfo(float).eps * sp.linalg.norm(A) * np.linalg.norm(res.x)
    floor = abs(b.mean()) * 10 / np.linalg.norm(b)
    assert res.residual_norm >= floor * (1 - 1e-9) - rounding / np.linalg.norm(b)


@pytest.mark.parametrize("method", SOLVERS.names())
def test_breakdown_returns_a_finite_iterate(method: str) -> None:
    """A = [[0, 1], [1, 0]], b = e1: <r~, A r> = 0 at once breaks every Lanczos-type method."""
    A = sp.csr_array(np.array([[0.0, 1.0], [1.0, 0.0]]))
    b = np.array([1.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        res = solve(A, b, method=method, preconditioner="none")
    assert np.isfinite(res.x).all()
    assert res.converged or "breakdown" in res.message
    _, info, _ = SOLVERS.get(method)(A, b, rtol=RTOL)
    assert (info == 0) == res.converged and (info < 0) == ("breakdown" in res.message)
    if method == "gmres":  # GMRES cannot break down on a non-singular matrix
        assert res.converged and res.iterations == 2


def test_residual_drift_restarts_then_gives_up() -> None:
    """A recurrence that claims convergence without progress: restarted, then reported."""
    runs = []

    def lying_steps(op, op_t, b, x, r, apply, apply_t, mon):
        runs.append(1)
        return mon.step(0.0)

    A = CASES[0].A
    _, info, history = krylov.run(lying_steps, A, CASES[0].b, None, RTOL, 0.0, 100, None, None)
    assert len(runs) == MAX_RESTARTS + 1 and info == len(runs) > 0
    assert len(history) == len(runs) + 1 and history[-1] == pytest.approx(1.0)


def test_gmres_restart_length() -> None:
    case = CASES[3]
    short = solve(case.A, case.b, method="gmres", preconditioner="none", restart=5, maxiter=5000)
    full = solve(case.A, case.b, method="gmres", preconditioner="none", restart=400)
    assert short.converged and full.converged and short.iterations > full.iterations
    # unrestarted GMRES minimises the residual: no method with the same Krylov space beats it
    cg = solve(CASES[0].A, CASES[0].b, method="cg", preconditioner="none")
    gm = solve(CASES[0].A, CASES[0].b, method="gmres", preconditioner="none", restart=400)
    assert gm.iterations <= cg.iterations
    with pytest.raises(InputError, match="restart"):
        solve(case.A, case.b, method="qmr", restart=5)


# --- inputs --------------------------------------------------------------------


def test_cg_refuses_a_nonsymmetric_matrix() -> None:
    case = CASES[3]
    with pytest.raises(InputError, match=r"method='cg'.*qmr"):
        SOLVERS.get("cg")(case.A, case.b)


def test_is_symmetric_matches_dense_check() -> None:
    for case in CASES:
        dense = case.A.toarray()
        assert is_symmetric(case.A) == bool(np.allclose(dense, dense.T, rtol=0, atol=1e-12))
    A = CASES[0].A.copy()
    A.data[3] += 1e-6
    assert not is_symmetric(A) and is_symmetric(A, rtol=1e-3)


def test_unknown_names_list_the_valid_ones() -> None:
    A, b = CASES[0].A, CASES[0].b
    with pytest.raises(UnknownNameError, match="method") as exc:
        solve(A, b, method="minres2")
    assert all(name in str(exc.value) for name in SOLVERS.names())
    with pytest.raises(UnknownNameError, match="preconditioner") as exc:
        solve(A, b, preconditioner="ssor")
    assert all(name in str(exc.value) for name in PRECONDITIONERS.names())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(b=np.ones(3)), "b must have shape"),
        (dict(b=np.full(400, np.nan)), "b contains a non-finite"),
        (dict(x0=np.ones(2)), "x0 must have shape"),
        (dict(A=np.ones((3, 4))), "square"),
        (dict(rtol=-1.0), "rtol"),
        (dict(rtol=0.0, atol=0.0), "both be 0"),
        (dict(atol=math.inf), "atol"),
        (dict(maxiter=0), "maxiter"),
        (dict(maxiter=2.5), "maxiter"),
        (dict(callback=3), "callback"),
        (dict(preconditioner=3), "preconditioner"),
    ],
)
def test_bad_input_is_a_clear_error(kwargs, match) -> None:
    args = dict(A=CASES[0].A, b=CASES[0].b) | kwargs
    with pytest.raises(InputError, match=match):
        solve(args.pop("A"), args.pop("b"), **args)


def test_nonfinite_matrix_entry_is_located() -> None:
    A = CASES[0].A.copy()
    A.data[A.indptr[5]] = np.inf
    with pytest.raises(InputError, match=r"A\[5, "):
        solve(A, CASES[0].b)


def test_zero_rhs_returns_zero() -> None:
    res = solve(CASES[0].A, np.zeros(400), x0=np.ones(400))
    assert res.converged and res.iterations == 0 and res.residual_norm == 0.0
    assert not res.x.any()


def test_timings_and_dense_input() -> None:
    A = CASES[0].A.toarray()
    res = solve(A, CASES[0].b, preconditioner="amg")
    assert res.converged and set(res.timings) == {"preconditioner", "solve"}
    assert all(t >= 0 for t in res.timings.values())


class _Opaque(spla.LinearOperator):
    """A preconditioner the solver knows nothing about (forces the general QMR)."""

    def __init__(self, M) -> None:
        super().__init__(np.float64, M.shape)
        self.M = M

    def _matvec(self, x):
        return self.M.matvec(x)

    def _rmatvec(self, x):
        return self.M.rmatvec(x)


@pytest.mark.parametrize("pc", ["none", "jacobi", "amg"])
@pytest.mark.parametrize("mixed", [False, True], ids=["S=-I", "S=diag"])
def test_sign_symmetric_qmr_agrees_with_the_general_qmr(pc: str, mixed: bool) -> None:
    """S A symmetric, S = sign(diag A): QMR takes its one-product form.

    S = -I (a negative Laplacian): the shadow starts agree up to scale, so the
    residual history is that of the two-product QMR.  Mixed signs (decoupled
    Dirichlet identity rows beside negative Laplacian rows): a different but
    equally valid shadow start; both reach the direct solution.
    """
    A = _dirichlet_poisson(24) if mixed else sp.csr_array(-poisson((24, 24), format="csr"))
    b = np.random.default_rng(3).standard_normal(A.shape[0])
    M = PRECONDITIONERS.get(pc)(A)
    assert krylov.sign_symmetry(A, M) is not None  # the fast path is taken
    assert krylov.sign_symmetry(A, _Opaque(M)) is None  # ... and here it is not
    fast = solve(A, b, preconditioner=M, rtol=1e-10)
    general = solve(A, b, preconditioner=_Opaque(M), rtol=1e-10)
    assert fast.converged and general.converged
    if not mixed:
        assert abs(fast.iterations - general.iterations) <= 1
        k = min(fast.iterations, general.iterations) // 2
        np.testing.assert_allclose(fast.residuals[:k], general.residuals[:k], rtol=1e-6)
    x = spla.spsolve(A.tocsc(), b)
    np.testing.assert_allclose(fast.x, x, rtol=0, atol=1e-8 * np.abs(x).max())


def test_is_sign_symmetric_matches_dense_check() -> None:
    from isph.poisson.symmetry import is_sign_symmetric

    A = _dirichlet_poisson(8)
    s = np.sign(A.diagonal())
    assert is_sign_symmetric(A, s) and not is_sign_symmetric(A, -s * (np.arange(64) % 2))
    B = A.copy()
    B.data[np.flatnonzero(B.indices != np.repeat(np.arange(64), np.diff(B.indptr)))[5]] *= 1.01
    dense = s[:, None] * B.toarray()
    assert is_sign_symmetric(B, s) == bool(np.allclose(dense, dense.T, rtol=0, atol=1e-12))
    C = sp.csr_array(A + sp.csr_array(([1e-3], ([0], [9])), shape=A.shape))  # pattern broken
    assert not is_sign_symmetric(C, s)


# --- operators: the same methods without a matrix ---------------------------------


class _Applied(Operator):
    """A matrix seen only through products (scipy's), as a matrix-free operator is."""

    def __init__(self, A, symmetric: bool) -> None:
        self.A, self.shape, self.symmetric = A, A.shape, symmetric

    def matvec_into(self, x, out):
        out[:] = self.A @ x
        return out

    def diagonal(self):
        return self.A.diagonal()

    def tocsr(self):
        return sp.csr_array(self.A)


@pytest.mark.parametrize("pc", ["none", "jacobi", "amg"])
@pytest.mark.parametrize("method", SOLVERS.names())
@pytest.mark.parametrize("case", CASES[:5], ids=lambda c: c.name)
def test_an_operator_is_solved_as_its_matrix(case: Case, method: str, pc: str) -> None:
    """Every method on an Operator: the direct solution, and the matrix's own iterates
    (the same products, named preconditioners built from its approximation)."""
    op = _Applied(case.A, case.symmetric)
    if method == "cg" and not case.symmetric:
        with pytest.raises(InputError, match="method='cg'"):
            solve(op, case.b, method=method, preconditioner=pc)
        return
    if _preconditioner(case, pc) is None:
        return
    res = solve(op, case.b, method=method, preconditioner=pc, rtol=RTOL)
    ref = solve(case.A, case.b, method=method, preconditioner=pc, rtol=RTOL)
    assert res.converged == ref.converged
    if not ref.converged:
        return
    err = np.linalg.norm(res.x - case.exact) / np.linalg.norm(case.exact)
    assert err <= 1.01 * case.cond * res.residual_norm + 1e3 * case.cond * np.finfo(float).eps
    # QMR's one-product form: a matrix takes it when S A is symmetric (tested), an
    # operator when it says it is symmetric with a positive diagonal.  Where both take
    # the same form, the recurrences are the matrix's, product by product
    M = _preconditioner(case, pc)
    if (krylov.sign_symmetry(case.A, M) is None) == (krylov.sign_symmetry(op, M) is None):
        assert res.iterations == ref.iterations
        np.testing.assert_allclose(res.residuals, ref.residuals, rtol=1e-6, atol=1e-14)


def test_a_symmetric_operator_takes_the_one_product_qmr() -> None:
    """diag > 0 and `symmetric`: QMR's sign-symmetric form (one product an iteration),
    with the history of the matrix's own fast path."""
    A = sp.csr_array(poisson((24, 24), format="csr"))
    b = np.random.default_rng(5).standard_normal(A.shape[0])
    calls = []

    class Counted(_Applied):
        def matvec_into(self, x, out):
            calls.append(1)
            return super().matvec_into(x, out)

    op = Counted(A, True)
    M = PRECONDITIONERS.get("jacobi")(A)
    assert krylov.sign_symmetry(op, M) is not None
    assert krylov.sign_symmetry(Counted(A, False), M) is None  # said non-symmetric: not taken
    res = solve(op, b, preconditioner=M, rtol=1e-10)
    ref = solve(A, b, preconditioner=M, rtol=1e-10)
    assert res.iterations == ref.iterations
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-9, atol=1e-12)
    assert len(calls) <= res.iterations + 2 * (1 + MAX_RESTARTS)  # one product an iteration


def test_an_operator_of_the_wrong_shape_is_refused() -> None:
    A = sp.csr_array(poisson((4, 4), format="csr"))
    op = _Applied(A, True)
    op.shape = (16, 15)
    with pytest.raises(InputError, match="square operator"):
        solve(op, np.ones(16))
    with pytest.raises(InputError, match="b must have shape"):
        solve(_Applied(A, True), np.ones(3))
