"""Boundary rows, Dirichlet elimination and the gauge of floating problems.

References: systems assembled here without elimination and solved with
``scipy.sparse.linalg.spsolve``; connected components by construction (clusters
placed far apart); the compatibility theory of :mod:`isph.poisson.boundary`
(closed-form lambda against the second-solve lambda).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from isph.errors import InputError
from isph.geometry import jitter, lattice
from isph.kernels import get_kernel
from isph.neighbours import find_neighbours
from isph.poisson import solve_poisson
from isph.poisson.boundary import (
    ROW_DIRICHLET,
    ROW_LAPLACIAN,
    ROW_NEUMANN,
    assemble_rhs,
    assemble_system,
    floating_gauge,
    parse_boundary,
    pin_residual,
    pinned,
    shifted,
    source_direction,
    source_shift,
)
from isph.poisson.gallery import box_problem
from isph.poisson.laplacian import LAPLACIANS
from isph.poisson.symmetry import is_symmetric

QUARTIC = get_kernel("quartic")


# --- parse_boundary ----------------------------------------------------------------


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1)[:, None]


def test_parse_boolean_masks_values_and_normals() -> None:
    n, d = 8, 2
    dmask = np.zeros(n, bool)
    dmask[[0, 3]] = True
    nmask = np.zeros(n, bool)
    nmask[[5, 6]] = True
    full_values = np.arange(n, dtype=float)
    normals = unit(np.random.default_rng(0).normal(size=(n, d)))
    bc = parse_boundary(n, d, dirichlet=(dmask, full_values), neumann=(nmask, normals, -1.5))
    expected_kind = np.full(n, ROW_LAPLACIAN)
    expected_kind[dmask] = ROW_DIRICHLET
    expected_kind[nmask] = ROW_NEUMANN
    np.testing.assert_array_equal(bc.kind, expected_kind)
    np.testing.assert_array_equal(bc.dirichlet, dmask)
    np.testing.assert_array_equal(bc.neumann, nmask)
    # (n,) values are read at the masked particles, a scalar fills the mask
    np.testing.assert_array_equal(bc.values, np.where(dmask, full_values, np.where(nmask, -1.5, 0)))
    np.testing.assert_array_equal(bc.normals[nmask], normals[nmask])
    assert np.all(bc.normals[~nmask] == 0.0)


def test_per_masked_values_and_index_masks() -> None:
    n, d = 10, 3
    idx = np.array([1, 4, 7])
    mask = np.zeros(n, bool)
    mask[idx] = True
    nrm = unit(np.random.default_rng(1).normal(size=(3, d)))
    a = parse_boundary(n, d, neumann=(idx, nrm, np.array([1.0, 2.0, 3.0])))
    b = parse_boundary(n, d, neumann=(mask, nrm, np.array([1.0, 2.0, 3.0])))
    for field in ("kind", "values", "normals"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(a.values[idx], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(a.normals[idx], nrm)
    # negative indices count from the end, as in numpy
    c = parse_boundary(n, d, dirichlet=(np.array([-1]), 4.0))
    assert c.kind[n - 1] == ROW_DIRICHLET and c.values[n - 1] == 4.0


def test_unsorted_index_mask_keeps_values_with_their_indices() -> None:
    n, d = 6, 2
    bc = parse_boundary(n, d, dirichlet=(np.array([5, 2]), np.array([50.0, 20.0])))
    assert bc.values[5] == 50.0 and bc.values[2] == 20.0


def test_overlapping_masks_are_refused_naming_the_particle() -> None:
    n, d = 6, 2
    normals = np.tile([1.0, 0.0], (n, 1))
    with pytest.raises(InputError, match=r"overlap.*particle 3\b"):
        parse_boundary(
            n, d, dirichlet=(np.array([1, 3]), 0.0), neumann=(np.array([3, 4]), normals, 0.0)
        )


@pytest.mark.parametrize("per_masked", [False, True])
def test_non_unit_normals_name_the_particle(per_masked: bool) -> None:
    n, d = 7, 2
    mask = np.array([0, 2, 5])
    normals = np.tile([0.0, 1.0], (n, 1))
    normals[5] = [0.0, 1.01]
    normals[1] = [3.0, 3.0]  # not masked: not checked
    given = normals[mask] if per_masked else normals
    with pytest.raises(InputError, match=r"unit length.*particle 5"):
        parse_boundary(n, d, neumann=(mask, given, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        (dict(dirichlet=(np.ones(5, bool), 0.0)), "dirichlet mask"),
        (dict(dirichlet=(np.ones(6, bool), np.ones(4))), "dirichlet values"),
        (dict(dirichlet=(np.array([0, 9]), 0.0)), "dirichlet mask"),
        (dict(dirichlet=(np.array([0.5]), 0.0)), "dirichlet mask"),
        (dict(dirichlet=(np.ones(6, bool),)), "dirichlet must be a tuple"),
        (dict(dirichlet=np.ones(6, bool)), "dirichlet must be a tuple"),
        (dict(neumann=(np.array([0]), 0.0)), "neumann must be a tuple"),
        (dict(neumann=(np.array([0, 1]), np.ones((6, 3)), 0.0)), "neumann normals"),
        (dict(neumann=(np.array([0, 1]), np.ones((3, 2)), 0.0)), "neumann normals"),
        (dict(neumann=(np.array([0]), np.array([[np.nan, 1.0]]), 0.0)), "neumann normals"),
        (dict(neumann=(np.array([0]), np.array([[0.0, 1.0]]), np.ones(2))), "neumann values"),
        (dict(dirichlet=(np.array([1]), np.inf)), "dirichlet values"),
    ],
)
def test_bad_boundary_input_names_the_argument(kwargs: dict, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        parse_boundary(6, 2, **kwargs)


# --- Dirichlet elimination -------------------------------------------------------------


def unreduced_system(nl, ops, bc, f):
    """Rows without elimination: Laplacian / Neumann rows as they are, u_i = g_i rows."""
    A = sp.csr_matrix((ops.data.copy(), nl.indices, nl.indptr), shape=(nl.n, nl.n)).tolil()
    b = f.copy()
    if ops.neumann is not None:
        N = sp.csr_matrix((ops.neumann.data, nl.indices, nl.indptr), shape=(nl.n, nl.n))
        for i in np.flatnonzero(bc.neumann):
            A[i, :] = N[i, :]
        b[bc.neumann] = (ops.neumann.f_coef * f + ops.neumann.g_coef * bc.values)[bc.neumann]
    for i in np.flatnonzero(bc.dirichlet):
        A[i, :] = 0.0
        A[i, i] = 1.0
    b[bc.dirichlet] = bc.values[bc.dirichlet]
    return A.tocsr(), b


@pytest.mark.parametrize("name", ["brookshaw", "consistent", "variable_density"])
def test_dirichlet_elimination_gives_the_unreduced_solution(name: str) -> None:
    p = box_problem(2, 12, disorder="jittered", boundary="mixed")
    dmask, dvals = p.dirichlet
    bc = parse_boundary(p.n, 2, dirichlet=p.dirichlet, neumann=p.neumann)
    nl = find_neighbours(p.points, p.h)
    V = np.full(p.n, p.volume)
    rho = np.random.default_rng(0).uniform(0.8, 1.2, p.n)
    scheme = LAPLACIANS.get(name)
    ops = scheme.build(nl, V, rho if scheme.needs_density else None, QUARTIC, bc)
    A, b = assemble_system(nl, ops, bc, p.f)
    np.testing.assert_array_equal(assemble_rhs(nl, ops, bc, p.f), b)  # the same pass
    # Dirichlet columns are gone (except the diagonal) and those rows are identity rows
    D = A[:, dmask].toarray()
    np.testing.assert_array_equal(D[~dmask], 0.0)
    np.testing.assert_array_equal(A[dmask].toarray()[:, dmask], np.eye(dmask.sum()))
    np.testing.assert_array_equal(b[dmask], dvals[dmask])
    Af, bf = unreduced_system(nl, ops, bc, p.f)
    u_elim = spla.spsolve(A.tocsc(), b)
    u_full = spla.spsolve(Af.tocsc(), bf)
    np.testing.assert_allclose(u_elim, u_full, rtol=1e-10, atol=1e-12)
    # and it approximates the exact solution (measured: consistent 4.6e-3, brookshaw 8.8e-2)
    assert p.error(u_elim) < (7e-3 if name == "consistent" else 0.15)


def test_elimination_keeps_a_symmetric_laplacian_symmetric() -> None:
    p = box_problem(2, 12, disorder="jittered")
    nl = find_neighbours(p.points, p.h)
    bc = parse_boundary(p.n, 2, dirichlet=p.dirichlet)
    ops = LAPLACIANS.get("brookshaw").build(nl, np.full(p.n, p.volume), None, QUARTIC)
    L = sp.csr_matrix((ops.data, nl.indices, nl.indptr), shape=(p.n, p.n))
    assert is_symmetric(L)
    A, _ = assemble_system(nl, ops, bc, p.f)
    assert is_symmetric(A)
    Af, _ = unreduced_system(nl, ops, bc, p.f)
    assert not is_symmetric(Af)  # without elimination it would not be


def test_neumann_particles_need_neumann_rows() -> None:
    p = box_problem(2, 6, boundary="neumann")
    nl = find_neighbours(p.points, p.h)
    bc = parse_boundary(p.n, 2, neumann=p.neumann)
    ops = LAPLACIANS.get("consistent").build(nl, np.full(p.n, p.volume), None, QUARTIC)
    with pytest.raises(InputError, match="Neumann"):
        assemble_system(nl, ops, bc, p.f)


# --- floating components -----------------------------------------------------------------


def clusters(count: int, m: int = 6):
    """`count` jittered unit squares, 10 apart: disconnected neighbour graphs."""
    dx = 1.0 / m
    square = lattice([0, 0], [1, 1], dx)
    parts = [jitter(square, dx, 0.5, seed=k) + np.array([10.0 * k, 0.0]) for k in range(count)]
    return np.concatenate(parts), dx, parts[0].shape[0]


def test_floating_components_of_disconnected_clusters() -> None:
    x, dx, size = clusters(3)
    n = x.shape[0]
    nl = find_neighbours(x, 1.3 * dx)
    # cluster 0 anchored by one Dirichlet particle, clusters 1 and 2 floating;
    # the first particle of cluster 1 is a Neumann particle (not a pin candidate)
    normals = np.tile([1.0, 0.0], (n, 1))
    bc = parse_boundary(
        n, 2, dirichlet=(np.array([3]), 1.0), neumann=(np.array([size]), normals, 0.0)
    )
    gauge = floating_gauge(nl, bc)
    assert gauge is not None and gauge.count == 2
    which = np.repeat(np.arange(3), size)
    np.testing.assert_array_equal(gauge.labels[which == 0], -1)
    assert len(set(gauge.labels[which == 1])) == 1 and len(set(gauge.labels[which == 2])) == 1
    assert gauge.labels[size] != gauge.labels[2 * size]
    np.testing.assert_array_equal(gauge.floating, which > 0)
    # one pin per floating component, inside it, on a Laplacian row (the first one)
    assert sorted(which[gauge.pins]) == [1, 2]
    assert np.all(bc.kind[gauge.pins] == ROW_LAPLACIAN)
    np.testing.assert_array_equal(np.sort(gauge.pins), [size + 1, 2 * size])
    # anchoring every cluster leaves nothing floating
    bc_all = parse_boundary(n, 2, dirichlet=(np.array([0, size, 2 * size]), 0.0))
    assert floating_gauge(nl, bc_all) is None


def test_floating_cluster_solution_is_gauged_and_anchored_cluster_is_not() -> None:
    x, dx, size = clusters(2, m=8)
    n = x.shape[0]
    u_ex = np.cos(1.3 * x[:, 0] + 0.7 * x[:, 1])
    f = -(1.3**2 + 0.7**2) * u_ex
    # cluster 0: Dirichlet on its rim; cluster 1: no boundary condition at all
    rim = np.zeros(n, bool)
    local = x[:size]
    rim[:size] = (np.minimum(local, 1 - local) < 0.6 * dx).any(axis=1)
    V = np.random.default_rng(2).uniform(0.8, 1.2, n) * dx * dx
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_poisson(
            x, f, volume=V, h=1.3 * dx, dirichlet=(rim, u_ex), laplacian="brookshaw"
        )
    assert res.compatibility_defect is not None
    np.testing.assert_allclose(res.u[rim], u_ex[rim], rtol=0, atol=1e-14)
    fl = slice(size, n)
    assert abs(np.sum(V[fl] * res.u[fl])) <= 1e-10 * np.sum(V[fl] * np.abs(res.u[fl]))


# --- compatibility of all-Neumann problems -----------------------------------------------


def test_all_neumann_consistent_compatibility_defect_shrinks() -> None:
    defects, errors = [], []
    for m in (16, 32, 64):
        p = box_problem(2, m, disorder="jittered", boundary="neumann")
        res = solve_poisson(**p.arguments(), laplacian="consistent")
        assert res.converged
        defects.append(res.compatibility_defect)
        errors.append(p.error(res.u))
    # measured: 7.9e-4, 1.5e-4, 2.5e-5 (about second order)
    assert defects[0] < 1.5e-3
    assert defects[0] > 2 * defects[1] > 4 * defects[2] > 0
    assert errors[0] > 3 * errors[1] > 9 * errors[2]


def test_all_neumann_solution_has_zero_volume_weighted_mean() -> None:
    p = box_problem(2, 16, disorder="jittered", boundary="neumann")
    V = p.volume * np.random.default_rng(3).uniform(0.8, 1.2, p.n)
    kw = p.arguments() | dict(volume=V)
    res = solve_poisson(**kw, laplacian="consistent")
    assert abs(np.sum(V * res.u)) <= 1e-12 * np.sum(V * np.abs(res.u))
    # the unpinned system holds in every row up to the removed uniform shift lambda c:
    # here c = 1 on all rows (Laplacian and Neumann rows both carry f)
    nl = res.neighbours
    bc = parse_boundary(p.n, 2, neumann=p.neumann)
    ops = LAPLACIANS.get("consistent").build(nl, V, None, QUARTIC, bc)
    A, b = assemble_system(nl, ops, bc, p.f)
    r = b - A @ res.u
    lam = r.mean()
    np.testing.assert_allclose(r, lam, rtol=0, atol=1e-7 * np.abs(b).max())
    assert res.compatibility_defect == pytest.approx(
        np.linalg.norm(np.full(p.n, lam)) / np.linalg.norm(b), rel=1e-5
    )


def test_closed_form_shift_equals_second_solve_shift() -> None:
    """Periodic brookshaw (left null vector V known): lambda = y.b / y.c equals
    the ratio of pin residuals of the two pinned solves, and the shifted data
    are solved in every row, the pin's own included."""
    m = 12
    dx = 1.0 / m
    x = jitter(lattice([0, 0], [1, 1], dx), dx, 0.5, seed=4) % 1.0
    n = x.shape[0]
    V = dx * dx * np.random.default_rng(5).uniform(0.8, 1.2, n)
    nl = find_neighbours(x, 1.3 * dx, periodic=(True, True), box=([0, 0], [1, 1]))
    bc = parse_boundary(n, 2)
    ops = LAPLACIANS.get("brookshaw").build(nl, V, None, QUARTIC)
    f = np.sin(2 * np.pi * x[:, 0]) + 0.3  # the 0.3 is incompatible with periodicity
    A, b = assemble_system(nl, ops, bc, f)
    gauge = floating_gauge(nl, bc)
    assert gauge.count == 1
    c = source_direction(bc, 0.0)
    lam_closed = source_shift(gauge, ops.left_null, b, c)
    A_pin = pinned(A, gauge.pins, symmetric=True).tocsc()
    rb, rc = b.copy(), c.copy()
    rb[gauge.pins] = 0.0
    rc[gauge.pins] = 0.0
    u_b, u_c = spla.spsolve(A_pin, rb), spla.spsolve(A_pin, rc)
    lam_solve = pin_residual(gauge, A, u_b, b) / pin_residual(gauge, A, u_c, c)
    np.testing.assert_allclose(lam_solve, lam_closed, rtol=1e-8)
    # the incompatible part is the mean source, V-weighted: lambda ~ 0.3
    assert lam_closed[0] == pytest.approx(np.sum(V * f) / np.sum(V), rel=1e-12)
    u = u_b - lam_closed[0] * u_c
    bs = shifted(gauge, b, lam_closed, c)
    np.testing.assert_allclose(A @ u, bs, rtol=0, atol=1e-9 * np.abs(b).max())
    assert abs(ops.left_null @ bs) <= 1e-12 * np.abs(ops.left_null * b).sum()


def test_connected_components_match_scipy() -> None:
    """The union-find labels split the graph exactly as scipy's csgraph does, and
    number the components by their smallest member."""
    from scipy.sparse.csgraph import connected_components as scipy_components

    from isph.poisson.boundary import connected_components

    rng = np.random.default_rng(5)
    for n, m in [(1, 0), (50, 20), (400, 300), (400, 1200)]:
        i, j = rng.integers(0, n, m), rng.integers(0, n, m)
        G = sp.csr_matrix((np.ones(m), (i, j)), shape=(n, n))  # directed edges, any order
        count, labels = connected_components(G.indptr, G.indices)
        ref_count, ref = scipy_components(G, directed=False)
        assert count == ref_count
        # the same partition: a bijection between the two labellings
        pairs = set(zip(labels.tolist(), ref.tolist(), strict=True))
        assert len(pairs) == count
        first = [int(np.flatnonzero(labels == c)[0]) for c in range(count)]
        assert first == sorted(first)
