"""The spatial partition and each rank's rows, checked in one process against the global build.

What the petsc backend does under ``mpiexec -n P`` per rank (partition, halo,
assembly of its own rows) is plain numpy and numba, so P ranks are played
here one after the other and compared with the one-process neighbour list and
system, which they must reproduce exactly.  No PETSc is needed.
"""

from __future__ import annotations

import numpy as np
import pytest

from isph.errors import InputError
from isph.kernels import get_kernel
from isph.neighbours import find_neighbours
from isph.poisson.boundary import assemble_system, parse_boundary
from isph.poisson.distributed import _merge_labels, assemble_local
from isph.poisson.gallery import annulus_problem, box_problem
from isph.poisson.laplacian import LAPLACIANS
from isph.poisson.options import SolverOptions
from isph.poisson.partition import (
    BITS,
    block_bounds,
    local_particles,
    morton_codes,
    partition,
)
from isph.poisson.problem import PoissonSetup


def test_morton_codes_interleave_the_axes() -> None:
    # corners of the bounding box: cells 0 and 2^BITS - 1 on each axis, axis 0 lowest bit
    x = np.array([[1.0, 1.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    ones = sum(1 << (2 * b) for b in range(BITS))  # the bits of axis 0
    assert morton_codes(x).tolist() == [3 * ones, 2 * ones, ones, 0]
    assert partition(x, 2).order.tolist() == [3, 2, 1, 0]
    assert partition(x, 1).order.tolist() == [0, 1, 2, 3]  # one block: the caller's order


def test_blocks_are_equal_and_compact() -> None:
    k = 40
    g = (np.arange(k) + 0.5) / k
    x = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    assert np.diff(block_bounds(10, 3)).tolist() == [3, 3, 4]
    halves = partition(x, 2)
    a, b = x[halves.owned(0)], x[halves.owned(1)]
    assert a.shape == b.shape == (k * k // 2, 2)
    assert a[:, 1].max() < b[:, 1].min()  # the top bit is the last axis: y < 1/2, y > 1/2
    quarters = partition(x, 4)
    for r in range(4):
        q = x[quarters.owned(r)]
        assert np.ptp(q, axis=0).max() < 0.5  # each block is one quadrant
    assert sorted(np.concatenate([quarters.owned(r) for r in range(4)])) == list(range(k * k))
    np.testing.assert_array_equal(quarters.order[quarters.position], np.arange(k * k))
    with pytest.raises(InputError, match="parts"):
        partition(x, k * k + 1)


@pytest.mark.parametrize(("periodic", "parts"), [(None, 3), ((True, False), 2), ((True, True), 4)])
def test_local_rows_equal_the_global_neighbour_rows(periodic, parts: int) -> None:
    p = box_problem(2, 24, disorder="jittered")
    box = ((0.0, 0.0), (1.0 + 1 / 24, 1.0 + 1 / 24)) if periodic else None
    h = np.full(p.n, p.h)
    everyone = find_neighbours(p.points, h, periodic=periodic, box=box)
    part = partition(p.points, parts)
    for rank in range(parts):
        owned = part.owned(rank)
        local = local_particles(p.points, h, 2.0, owned, periodic, box)
        nl = local.neighbours
        for i, row in zip(owned, local.rows, strict=True):
            ours = slice(nl.indptr[row], nl.indptr[row + 1])
            theirs = slice(everyone.indptr[i], everyone.indptr[i + 1])
            np.testing.assert_array_equal(local.ids[nl.indices[ours]], everyone.indices[theirs])
            np.testing.assert_array_equal(nl.r[ours], everyone.r[theirs])
        # the halo is exactly the other ranks' neighbours of the own particles
        rows = np.concatenate([everyone.indices[everyone.indptr[i] : everyone.indptr[i + 1]]
                               for i in owned])  # fmt: skip
        halo = np.setdiff1d(rows, owned)
        np.testing.assert_array_equal(np.sort(local.ids[local.halo]), halo)


@pytest.mark.parametrize(
    ("make", "laplacian"),
    [
        (lambda: box_problem(2, 20, disorder="jittered", boundary="mixed"), "consistent"),
        (lambda: box_problem(2, 20, disorder="jittered", boundary="neumann"), "brookshaw"),
        (lambda: annulus_problem(16), "consistent"),
    ],
)
def test_ranks_assemble_the_global_rows(make, laplacian: str) -> None:
    """Three ranks' rows, stacked in global order, are the one-process system, bit for bit."""
    p = make()
    n, d = p.points.shape
    bc = parse_boundary(n, d, p.dirichlet, p.neumann)
    kernel = get_kernel("quartic")
    v, h = np.full(n, p.volume), np.full(n, p.h)
    setup = PoissonSetup(p.points, p.f, v, h, bc, "quartic", laplacian, None,
                         SolverOptions(method="qmr", preconditioner="jacobi", rtol=1e-8), None)
    nl = find_neighbours(p.points, h)
    ops = LAPLACIANS.get(laplacian).build(nl, v, None, kernel, bc, False)
    A, b = assemble_system(nl, ops, bc, p.f)
    part = partition(p.points, 3)
    stacked = [assemble_local(setup, local_particles(p.points, h, 2.0, part.owned(r)),
                              part.position) for r in range(3)]  # fmt: skip
    order = part.order
    rows = np.concatenate([s.rows.toarray() for s in stacked])
    expected = A.toarray()[np.ix_(order, order)]
    np.testing.assert_array_equal(rows, expected)
    np.testing.assert_array_equal(np.concatenate([s.rhs for s in stacked]), b[order])
    np.testing.assert_array_equal(np.concatenate([s.kind for s in stacked]), bc.kind[order])


def test_merge_labels_joins_components_met_at_the_borders() -> None:
    # rank A sees its component {0, 1, 2} (label 0) touch particle 5 in its halo;
    # rank B's component {5, 6} (label 5) touches 2; component 9 touches nothing
    pairs = np.array([[0, 2], [0, 5], [5, 5], [5, 2]])
    assert _merge_labels(np.array([0, 5, 9]), pairs).tolist() == [0, 0, 9]
    assert _merge_labels(np.array([4, 7]), np.zeros((0, 2), dtype=np.int64)).tolist() == [4, 7]
