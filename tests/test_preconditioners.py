"""Preconditioners: exact transposes, exactness where the theory says so, clear refusals.

Every registered preconditioner is checked for ``<M^{-1} x, y> == <x, M^{-T} y>``
on symmetric and non-symmetric matrices (parametrised over the registry); IC(0)
is compared with a dense numpy reference.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pyamg.gallery import poisson

from isph.errors import InputError, SingularSystemError
from isph.poisson.preconditioners import PRECONDITIONERS, Preconditioner, build_ic, build_ilu
from isph.poisson.solvers import solve


def _mixed_rows(k: int) -> sp.csr_array:
    """Laplacian rows (negative diagonal) inside a k x k grid, identity rows on its edge."""
    inner = np.zeros((k, k), dtype=bool)
    inner[1:-1, 1:-1] = True
    D, E = (sp.diags_array(m.ravel().astype(float)) for m in (inner, ~inner))
    return sp.csr_array(-(D @ poisson((k, k), format="csr") @ D) + E)


def _convection(k: int, c: float) -> sp.csr_array:
    d1 = sp.diags_array([-np.ones(k - 1), np.ones(k - 1)], offsets=[-1, 1])
    conv = sp.kron(sp.eye_array(k), d1)
    return sp.csr_array(poisson((k, k), format="csr") + 0.5 * c * conv)


MATRICES = {
    "spd": poisson((24, 24), format="csr"),
    "negative_definite": -poisson((24, 24), format="csr"),
    "mixed_sign_rows": _mixed_rows(24),
    "nonsymmetric": _convection(24, 1.2),
    "nonsymmetric_negative": -_convection(24, 1.2),
}
SYMMETRIC = {"spd", "negative_definite", "mixed_sign_rows"}


@pytest.mark.parametrize("matrix", MATRICES)
@pytest.mark.parametrize("name", PRECONDITIONERS.names())
def test_transpose_identity(name: str, matrix: str) -> None:
    A = MATRICES[matrix]
    if name == "ic" and matrix not in SYMMETRIC:
        with pytest.raises(InputError, match=r"symmetric.*ilu"):
            PRECONDITIONERS.get(name)(A)
        return
    M = PRECONDITIONERS.get(name)(A)
    assert isinstance(M, Preconditioner) and M.name == name and M.shape == A.shape
    rng = np.random.default_rng(11)
    for _ in range(3):
        x, y = rng.standard_normal((2, A.shape[0]))
        Mx, Mty = M.matvec(x), M.rmatvec(y)
        scale = np.linalg.norm(Mx) * np.linalg.norm(y) + np.linalg.norm(x) * np.linalg.norm(Mty)
        assert abs(Mx @ y - x @ Mty) <= 1e-13 * scale
        if M.symmetric:
            assert abs(Mx @ y - x @ M.matvec(y)) <= 1e-13 * scale
        out = np.empty_like(x)
        assert M.matvec_into(x, out) is out
        np.testing.assert_array_equal(out, Mx)


@pytest.mark.parametrize("matrix", MATRICES)
@pytest.mark.parametrize("name", PRECONDITIONERS.names())
def test_preconditioning_helps(name: str, matrix: str) -> None:
    """QMR iterations with M are no more than without (amg, ilu: far fewer)."""
    A = MATRICES[matrix]
    if name == "ic" and matrix not in SYMMETRIC:
        return
    b = np.random.default_rng(2).standard_normal(A.shape[0])
    plain = solve(A, b, method="qmr", preconditioner="none")
    res = solve(A, b, method="qmr", preconditioner=name)
    assert res.converged and res.iterations <= plain.iterations + 1
    if name in ("ilu", "amg"):
        assert res.iterations <= plain.iterations / 3


def test_jacobi_zero_diagonal_names_the_row() -> None:
    A = poisson((5, 5), format="lil")
    A[7, 7] = 0.0
    for name in ("jacobi", "ic", "amg"):
        with pytest.raises(InputError, match=r"A\[7, 7\] == 0.*row 7"):
            PRECONDITIONERS.get(name)(sp.csr_array(A))


def test_jacobi_is_the_inverse_diagonal() -> None:
    A = MATRICES["mixed_sign_rows"]
    x = np.random.default_rng(0).standard_normal(A.shape[0])
    np.testing.assert_allclose(PRECONDITIONERS.get("jacobi")(A).matvec(x), x / A.diagonal())


def test_ilu_without_dropping_is_exact() -> None:
    A = MATRICES["nonsymmetric"]
    M = build_ilu(A, drop_tol=0.0, fill_factor=100)
    x = np.random.default_rng(1).standard_normal(A.shape[0])
    np.testing.assert_allclose(M.matvec(A @ x), x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(M.rmatvec(A.T @ x), x, rtol=1e-10, atol=1e-10)


def test_ilu_of_a_singular_matrix_is_a_clear_error() -> None:
    A = sp.csr_array(np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(SingularSystemError, match="ilu"):
        build_ilu(A, drop_tol=0.0)


def _ic0_dense(B: np.ndarray) -> np.ndarray:
    """Reference IC(0), right-looking on the dense lower triangle with the pattern of B."""
    L = np.tril(B).astype(float)
    pattern = L != 0
    n = len(L)
    for k in range(n):
        L[k, k] = np.sqrt(L[k, k])
        L[k + 1 :, k] /= L[k, k]
        col = L[k + 1 :, k]
        L[k + 1 :, k + 1 :] -= np.tril(np.outer(col, col)) * pattern[k + 1 :, k + 1 :]
    return L


@pytest.mark.parametrize("matrix", sorted(SYMMETRIC))
def test_ic_matches_dense_reference(matrix: str) -> None:
    A = MATRICES[matrix][:100, :100]  # a leading block keeps the dense reference cheap
    s = np.sign(A.diagonal())
    L = _ic0_dense(s[:, None] * A.toarray())
    M = build_ic(A)
    x = np.random.default_rng(5).standard_normal(100)
    expected = np.linalg.solve(L @ L.T, s * x)
    np.testing.assert_allclose(M.matvec(x), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(M.L.toarray(), L, rtol=1e-12, atol=1e-14)


def test_ic_of_a_tridiagonal_matrix_is_exact_cholesky() -> None:
    A = sp.csr_array(poisson((50,), format="csr"))  # no fill-in: IC(0) = Cholesky
    x = np.random.default_rng(3).standard_normal(50)
    np.testing.assert_allclose(build_ic(A).matvec(A @ x), x, rtol=1e-10)


def test_ic_breakdown_retries_with_a_diagonal_shift() -> None:
    # symmetric, positive diagonal, indefinite: pivot 1 - 4 < 0 without a shift
    A = sp.csr_array(np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.warns(RuntimeWarning, match="broke down"):
        M = build_ic(A)
    # L L^T = B + alpha diag(B) with (1 + alpha)^2 > 4 for the first working doubling of 1e-3
    alpha = 1e-3 * 2 ** np.ceil(np.log2(1.0 / 1e-3))
    LLt = (M.L @ M.L.T).toarray()
    np.testing.assert_allclose(LLt, [[1 + alpha, 2.0], [2.0, 1 + alpha]], rtol=1e-12)


def test_amg_is_a_strong_preconditioner_for_cg() -> None:
    A = -poisson((64, 64), format="csr")
    b = np.random.default_rng(4).standard_normal(A.shape[0])
    amg = solve(A, b, method="cg", preconditioner="amg")
    jac = solve(A, b, method="cg", preconditioner="jacobi")
    assert amg.converged and jac.converged
    assert amg.iterations <= 20 < 100 <= jac.iterations


def _hybrid_cycle(levels, coarse: np.ndarray, b: np.ndarray, gamma: int) -> np.ndarray:
    """The block cycle from dense matrices: forward Gauss-Seidel on D + L_B (the
    lower part inside the diagonal blocks) from zero, P^T of the residual, the
    coarse correction (`gamma` cycles of the next level, each on the last one's
    residual; the coarsest solved), then Gauss-Seidel on D + L_B^T from the
    corrected x."""
    lvl, rest = levels[0], levels[1:]
    A, P = lvl.A.toarray(), lvl.P.toarray()
    block = np.repeat(np.arange(lvl.cuts.size - 1), np.diff(lvl.cuts))
    M = np.tril(A) * (block[:, None] == block[None, :])
    x = np.linalg.solve(M, b)
    bc = P.T @ (b - A @ x)
    if rest:
        Ac = rest[0].A.toarray()
        xc = np.zeros_like(bc)
        for _ in range(gamma):
            xc = xc + _hybrid_cycle(rest, coarse, bc - Ac @ xc, gamma)
    else:
        xc = coarse @ bc
    x = x + P @ xc
    return x + np.linalg.solve(M.T, b - A @ x)


@pytest.mark.parametrize("cycle", ["V", "W"])
@pytest.mark.parametrize("blocks", [1, 2, 3])
def test_amg_block_sweeps_are_the_hybrid_gauss_seidel_cycle(blocks: int, cycle: str) -> None:
    """Every level cut into row blocks swept at once is, entry for entry, the V- or
    W-cycle of Gauss-Seidel on each block's own rows; it stays symmetric (CG's need),
    and the couplings it drops across the blocks cost no CG iterations on a 2D
    Laplacian."""
    A = sp.csr_array(poisson((14, 14), format="csr"))
    M = PRECONDITIONERS.get("amg")(A, max_coarse=10, blocks=blocks, block_nnz=1, cycle=cycle)
    assert len(M.levels) >= 2 and all(lvl.cuts.size == blocks + 1 for lvl in M.levels)
    gamma = {"V": 1, "W": 2}[cycle]
    dense = np.column_stack([M.matvec(e) for e in np.eye(A.shape[0])])
    ref = np.column_stack(
        [_hybrid_cycle(M.levels, M.coarse, e, gamma) for e in np.eye(A.shape[0])]
    )
    np.testing.assert_allclose(dense, ref, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(dense, dense.T, rtol=1e-11, atol=1e-13)
    big = sp.csr_array(poisson((64, 64), format="csr"))
    b = np.random.default_rng(4).standard_normal(big.shape[0])
    its = [
        solve(big, b, method="cg", rtol=1e-8,
              preconditioner=PRECONDITIONERS.get("amg")(big, blocks=k, block_nnz=1)).iterations
        for k in (1, blocks)
    ]  # fmt: skip
    assert its[1] <= its[0] + 1


def test_amg_blocks_and_cycle_are_checked() -> None:
    with pytest.raises(ValueError, match="blocks"):
        PRECONDITIONERS.get("amg")(MATRICES["spd"], blocks=0)
    with pytest.raises(ValueError, match=r"cycle.*\['V', 'W'\]"):
        PRECONDITIONERS.get("amg")(MATRICES["spd"], cycle="F")


def test_the_w_cycle_takes_fewer_cg_iterations_than_the_v_cycle() -> None:
    """On a 2D Laplacian of 1e5 unknowns (aggregates of ~9 points: levels 1e5, 1.1e4,
    ...) the W-cycle's second coarse correction makes CG converge in fewer iterations."""
    A = sp.csr_array(poisson((320, 320), format="csr"))
    b = np.random.default_rng(2).standard_normal(A.shape[0])
    its = {c: solve(A, b, method="cg", rtol=1e-8,
                    preconditioner=PRECONDITIONERS.get("amg")(A, cycle=c)).iterations
           for c in ("V", "W")}  # fmt: skip
    assert its["W"] < its["V"]


def test_amg_nonsymmetric_transpose_is_the_transposed_cycle() -> None:
    """rmatvec of the non-symmetric cycle equals the dense transpose of matvec."""
    A = _convection(8, 1.5)
    M = PRECONDITIONERS.get("amg")(A, max_coarse=10)
    assert len(M.levels) > 1 and not M.symmetric
    dense = np.column_stack([M.matvec(e) for e in np.eye(64)])
    dense_t = np.column_stack([M.rmatvec(e) for e in np.eye(64)])
    np.testing.assert_allclose(dense_t, dense.T, rtol=1e-12, atol=1e-14)
    assert np.abs(dense - dense.T).max() > 1e-3  # a genuinely non-symmetric operator


def test_amg_of_the_same_matrix_is_the_same_preconditioner() -> None:
    """The non-symmetric set-up's eigenvalue estimates start from PyAMG's random
    vectors: two builds differed (a stagnating solve took 451-627 iterations from one
    call to the next).  Seeded, they agree bitwise, and the caller's global generator
    is left where it was."""
    A = MATRICES["nonsymmetric"]
    r = np.random.default_rng(3).standard_normal(A.shape[0])
    np.random.seed(7)  # noqa: NPY002 - the global generator PyAMG draws from
    expected = np.random.rand(4)  # noqa: NPY002
    np.random.seed(7)  # noqa: NPY002
    first = PRECONDITIONERS.get("amg")(A, max_coarse=10)
    assert np.array_equal(np.random.rand(4), expected)  # noqa: NPY002
    second = PRECONDITIONERS.get("amg")(A, max_coarse=10)
    assert not first.symmetric and len(first.levels) > 1
    assert np.array_equal(first.matvec(r), second.matvec(r))
    assert np.array_equal(first.rmatvec(r), second.rmatvec(r))


def test_preconditioners_work_with_scipy_solvers() -> None:
    A = MATRICES["nonsymmetric"]
    b = np.ones(A.shape[0])
    M = PRECONDITIONERS.get("ilu")(A)
    x, info = spla.qmr(A, b, M1=M, M2=spla.aslinearoperator(sp.eye_array(A.shape[0])), rtol=1e-10)
    assert info == 0 and np.linalg.norm(b - A @ x) <= 1e-10 * np.linalg.norm(b)


# --- a preconditioner reused on a changed set of unknowns ---------------------


def _grid_system(k: int, keep: np.ndarray) -> sp.csr_array:
    """The 5-point Laplacian of a k x k grid on the unknowns `keep` (the others held at 0)."""
    A = poisson((k, k), format="csr")
    return sp.csr_array(A[keep][:, keep])


def _changed_sets(k: int, share: float, seed: int = 3):
    """(old ids, new ids): the unknowns of a k x k grid below a free surface (a row
    per column), then a `share` of the columns one row higher or lower, as a moving
    free surface changes the set of pressure unknowns."""
    rng = np.random.default_rng(seed)
    top = k // 2 + np.round(3 * np.sin(np.linspace(0, 3, k))).astype(int)
    moved = top.copy()
    cols = rng.choice(k, size=max(1, round(share * k)), replace=False)
    moved[cols] += rng.choice([-1, 1], size=cols.size)
    row, col = np.divmod(np.arange(k * k), k)
    return np.flatnonzero(row < top[col]), np.flatnonzero(row < moved[col])


def test_embedded_is_the_old_preconditioner_on_the_kept_unknowns_and_jacobi_elsewhere() -> None:
    from isph.poisson.preconditioners import Embedded

    old, new = _changed_sets(20, 0.3)
    A_old, A_new = _grid_system(20, old), _grid_system(20, new)
    M0 = PRECONDITIONERS.get("amg")(A_old)
    M = Embedded(M0, new, old, A_new.diagonal())
    # the dense reference: E^T M0 E + J, E the 0/1 map of the kept ids to their old rows
    dense0 = np.column_stack([M0.matvec(e) for e in np.eye(old.size)])
    E = (old[:, None] == new[None, :]).astype(float)
    fresh = ~E.any(axis=0)
    ref = E.T @ dense0 @ E + np.diag(np.where(fresh, 1.0 / A_new.diagonal(), 0.0))
    r = np.random.default_rng(1).standard_normal(new.size)
    np.testing.assert_allclose(M.matvec(r), ref @ r, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(M.rmatvec(r), ref.T @ r, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(M.matvec(r), M.matvec(r), rtol=0, atol=0)  # no state left
    assert M.changed == int(fresh.sum()) + np.setdiff1d(old, new).size > 0
    s = np.random.default_rng(2).standard_normal(new.size)
    assert np.isclose(s @ M.matvec(r), r @ M.matvec(s), rtol=1e-12)  # symmetric for CG


def test_embedded_amg_preconditions_cg_as_well_as_a_fresh_one() -> None:
    from isph.poisson.preconditioners import Embedded

    k = 60
    old, new = _changed_sets(k, 0.03)
    A = _grid_system(k, new)
    b = np.random.default_rng(0).standard_normal(new.size)
    fresh = solve(A, b, method="cg", preconditioner=PRECONDITIONERS.get("amg")(A), rtol=1e-8)
    M = Embedded(PRECONDITIONERS.get("amg")(_grid_system(k, old)), new, old, A.diagonal())
    kept = solve(A, b, method="cg", preconditioner=M, rtol=1e-8)
    plain = solve(A, b, method="cg", preconditioner="jacobi", rtol=1e-8)
    assert fresh.converged and kept.converged
    assert kept.iterations <= 1.5 * fresh.iterations < plain.iterations
    np.testing.assert_allclose(A @ kept.x, b, atol=1e-6 * np.linalg.norm(b))


def test_preconditioner_cache_embeds_small_changes_and_rebuilds_large_ones() -> None:
    from isph.flow.projection import PreconditionerCache
    from isph.poisson.preconditioners import Embedded

    k = 30
    old, small = _changed_sets(k, 0.02)
    large = old[old < (k // 4) * k]  # the surface fallen to a quarter of the height
    cache = PreconditionerCache(max_age=10, max_change=0.1)
    M, built = cache.get(_grid_system(k, old), "amg", old)
    assert built and not isinstance(M, Embedded)
    M1, built = cache.get(_grid_system(k, small), "amg", small)
    assert not built and isinstance(M1, Embedded) and M1.inner is M
    assert np.array_equal(cache.key, old)  # still the set it was built on
    # a checkpoint restores the same preconditioner on the changed set
    twin = PreconditionerCache(max_age=10, max_change=0.1)
    twin.load_state_dict(*cache.state_dict())
    r = np.random.default_rng(4).standard_normal(small.size)
    M2, _ = twin.get(_grid_system(k, small), "amg", small)
    np.testing.assert_array_equal(M2.matvec(r), M1.matvec(r))
    M3, built = cache.get(_grid_system(k, large), "amg", large)  # half changed > 10 %
    assert built and not isinstance(M3, Embedded) and np.array_equal(cache.key, large)


def test_a_kept_amg_holds_one_copy_of_its_matrix() -> None:
    """The step keeps two AMG hierarchies (the pressure's S, the zero-sum graph
    Laplacian) between steps: the cache's copy of the matrix (for checkpoints) is the
    hierarchy's finest level, not a second copy (3D dam break nx 40: the step's peak
    memory 1432 -> 1324 MB).  A matrix with negative diagonal rows still gets its own
    scaled copy, and the caller's matrix is never changed."""
    from isph.flow.projection import PreconditionerCache

    A = poisson((20, 20), format="csr")
    cache = PreconditionerCache()
    M, built = cache.get(A, "amg", np.arange(A.shape[0]))
    finest = M.levels[0].A
    assert built and np.shares_memory(finest.data, cache.matrix.data)
    assert not np.shares_memory(cache.matrix.data, A.data)
    negative = sp.csr_array(-A)
    data = negative.data.copy()
    M = PRECONDITIONERS.get("amg")(negative)
    assert not np.shares_memory(M.levels[0].A.data, negative.data)
    np.testing.assert_array_equal(negative.data, data)
    r = np.random.default_rng(0).standard_normal(A.shape[0])
    np.testing.assert_allclose(M.matvec(r), -PRECONDITIONERS.get("amg")(A).matvec(r), rtol=1e-12)
