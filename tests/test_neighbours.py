"""Verification of isph.neighbours.find_neighbours against a brute-force search.

The reference below looks at all n^2 pairs with numpy.  It uses the same
floating-point criterion as the documented contract,

    |x_i - x_j|^2 < (kappa h_ij)^2,    h_ij = (h_i + h_j) / 2,   self included,

with the minimum image written differently (floor(t/L + 1/2) instead of rint; the
two agree on every pair closer than L/2, and a periodic box is at least
3 kappa max(h) long).  Pairs exactly at the cut-off are therefore classified the
same way by both, and patterns can be compared exactly.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from isph.errors import InputError
from isph.neighbours import NeighbourList, find_neighbours


def brute_force(x, h, support=2.0, periodic=None, box=None, apart=None):
    """All pairs (i, j) with |x_i - x_j| < support * (h_i + h_j) / 2, O(n^2), less
    those of two different `apart` particles.

    Returns (mask, dx) with mask[i, j] the neighbour relation and dx[i, j] = x_i - x_j
    (minimum image on periodic axes).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    n, d = x.shape
    h = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
    per = np.zeros(d, bool) if periodic is None else np.asarray(periodic, bool)
    dx = x[:, None, :] - x[None, :, :]
    for a in np.flatnonzero(per):
        length = float(box[1][a]) - float(box[0][a])
        dx[..., a] -= length * np.floor(dx[..., a] / length + 0.5)
    r2 = np.zeros((n, n))
    for a in range(d):  # same summation order as any straightforward loop
        r2 += dx[..., a] * dx[..., a]
    rc = support * (0.5 * (h[:, None] + h[None, :]))
    mask = r2 < rc * rc
    if apart is not None:
        mask &= ~(apart[:, None] & apart[None, :]) | np.eye(n, dtype=bool)
    return mask, dx


def assert_matches_brute_force(
    nl: NeighbourList, x, h, support=2.0, periodic=None, box=None, apart=None
):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    n, d = x.shape
    mask, dx = brute_force(x, h, support, periodic, box, apart)
    rows, cols = np.nonzero(mask)  # row-major: rows ascending, columns ascending in a row
    assert isinstance(nl, NeighbourList)
    assert nl.n == n and nl.dim == d and nl.nnz == rows.size
    assert nl.indptr.dtype == np.int64 and nl.indices.dtype == np.int32
    assert nl.indptr.shape == (n + 1,) and nl.indptr[0] == 0
    np.testing.assert_array_equal(nl.indptr, np.concatenate([[0], np.cumsum(mask.sum(axis=1))]))
    np.testing.assert_array_equal(nl.indices, cols)
    np.testing.assert_array_equal(nl.rows(), rows)
    # rows sorted strictly ascending, self always present
    same_row = np.diff(nl.rows()) == 0
    assert np.all(np.diff(nl.indices.astype(np.int64))[same_row] > 0)
    assert np.all(mask[np.arange(n), np.arange(n)])
    # pair vectors and distances
    assert nl.dx.shape == (rows.size, d) and nl.r.shape == (rows.size,)
    scale = max(1.0, float(np.abs(x).max()))
    np.testing.assert_allclose(nl.dx, dx[rows, cols], rtol=0, atol=1e-15 * scale)
    r_ref = np.sqrt((dx[rows, cols] ** 2).sum(axis=1))
    np.testing.assert_allclose(nl.r, r_ref, rtol=1e-15, atol=1e-15 * scale)
    np.testing.assert_allclose(nl.r, np.linalg.norm(nl.dx, axis=1), rtol=1e-14, atol=0)
    # symmetry: pattern equal to its transpose, dx antisymmetric, r symmetric
    assert np.array_equal(mask, mask.T)
    position = np.full((n, n), -1)
    position[rows, cols] = np.arange(rows.size)
    mirror = position[cols, rows]
    assert np.all(mirror >= 0)
    np.testing.assert_array_equal(nl.dx[mirror], -nl.dx)
    np.testing.assert_array_equal(nl.r[mirror], nl.r)
    # helpers
    hh = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
    np.testing.assert_array_equal(nl.h, hh)
    np.testing.assert_array_equal(nl.counts(), mask.sum(axis=1) - 1)
    np.testing.assert_allclose(nl.pair_h(), 0.5 * (hh[rows] + hh[cols]), rtol=1e-15)
    assert nl.support == support


def _lattice(shape, spacing=1.0, origin=0.0):
    axes = [origin + spacing * np.arange(m) for m in shape]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(shape))


# ------------------------------------------------------------ random clouds


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("support", [2.0, 3.0])
def test_random_cloud_uniform_h(dim, support):
    rng = np.random.default_rng(100 + dim)
    n = {1: 400, 2: 700, 3: 900}[dim]
    x = rng.uniform(-1.0, 2.0, (n, dim))
    h = {1: 0.01, 2: 0.05, 3: 0.15}[dim]
    nl = find_neighbours(x, h, support=support)
    assert_matches_brute_force(nl, x, h, support)
    assert nl.counts().mean() > 2.0  # a search that finds something


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_random_cloud_variable_h(dim):
    rng = np.random.default_rng(200 + dim)
    n = 600
    x = rng.uniform(0.0, 1.0, (n, dim)) * [1.0, 0.5, 2.0][:dim]
    h = rng.uniform(0.02, 0.12, n) * (1.0 + 2.0 * (rng.random(n) < 0.05))  # a few large h
    nl = find_neighbours(x, h)
    assert_matches_brute_force(nl, x, h)
    # the symmetric h_ij makes some pairs neighbours that kappa*h_i alone would not
    mask, _ = brute_force(x, h)
    r = np.linalg.norm(x[:, None] - x[None], axis=-1)
    assert np.any(mask & (r >= 2.0 * h[:, None]))


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("h_over_dx", [1.3, 1.5])
def test_jittered_lattice(dim, h_over_dx):
    rng = np.random.default_rng(300 + dim)
    dx = 0.1
    shape = {1: (200,), 2: (30, 25), 3: (10, 9, 8)}[dim]
    x = _lattice(shape, dx, origin=-0.37) + rng.uniform(-0.05, 0.05, (np.prod(shape), dim)) * dx
    h = h_over_dx * dx
    nl = find_neighbours(x, h)
    assert_matches_brute_force(nl, x, h)


def test_input_order_does_not_matter():
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 1, (500, 2))
    h = rng.uniform(0.02, 0.05, 500)
    perm = rng.permutation(500)
    a = find_neighbours(x, h)
    b = find_neighbours(x[perm], h[perm])
    pairs_a = set(zip(a.rows().tolist(), a.indices.tolist(), strict=True))
    pairs_b = {(int(perm[i]), int(perm[j])) for i, j in zip(b.rows(), b.indices, strict=True)}
    assert pairs_a == pairs_b


def test_list_input_and_1d_vector_of_points():
    x = [0.0, 0.3, 0.5, 2.0]
    nl = find_neighbours(x, 0.2)  # shape (n,) means n points on a line
    assert nl.dim == 1
    assert_matches_brute_force(nl, np.array(x)[:, None], 0.2)
    np.testing.assert_array_equal(nl.indptr, [0, 2, 5, 7, 8])  # rc = 0.4
    np.testing.assert_array_equal(nl.indices, [0, 1, 0, 1, 2, 1, 2, 3])


# ------------------------------------------------------------------ periodic


@pytest.mark.parametrize(
    "periodic",
    [(True,), (True, False), (False, True), (True, True), (True, False, True), (True, True, True)],
    ids=str,
)
def test_periodic_random_cloud(periodic):
    d = len(periodic)
    rng = np.random.default_rng(17 * d + sum(periodic))
    lo = np.array([-1.0, 0.5, 2.0])[:d]
    hi = lo + np.array([1.0, 1.5, 0.8])[:d]
    n = 500
    x = lo + rng.random((n, d)) * (hi - lo)
    h = rng.uniform(0.03, 0.07, n)
    box = (lo, hi)
    nl = find_neighbours(x, h, periodic=periodic, box=box)
    assert_matches_brute_force(nl, x, h, 2.0, periodic, box)
    # some pairs are neighbours only through the wrap
    crossing = np.abs(nl.dx - (x[nl.rows()] - x[nl.indices])).max(axis=1) > 0
    assert crossing.any()
    # dx is the minimum image: never longer than half the box
    assert np.all(np.abs(nl.dx) <= 0.5 * (hi - lo) + 1e-15)


def test_periodic_pairs_across_opposite_faces():
    box = ([0.0, 0.0], [1.0, 2.0])
    x = np.array(
        [
            [0.01, 1.0],  # 0 <-> 1 through x = 0 / 1
            [0.99, 1.0],
            [0.5, 0.02],  # 2 <-> 3 and 2 <-> 4 through y = 0 / 2
            [0.5, 1.97],
            [0.52, 1.99],
            [0.5, 1.0],  # isolated
            [0.995, 1.995],  # 6 <-> 7 through the corner
            [0.005, 0.005],
        ]
    )
    nl = find_neighbours(x, 0.03, periodic=[True, True], box=box)  # cut-off 0.06
    assert_matches_brute_force(nl, x, 0.03, 2.0, [True, True], box)
    pairs = {
        (int(i), int(j)): d for i, j, d in zip(nl.rows(), nl.indices, nl.dx, strict=True) if i != j
    }
    expected = {
        (0, 1): [0.02, 0.0],
        (2, 3): [0.0, 0.05],
        (2, 4): [-0.02, 0.03],
        (3, 4): [-0.02, -0.02],
        (6, 7): [-0.01, -0.01],
    }  # x_i - x_j, minimum image
    expected.update({(j, i): [-v for v in d] for (i, j), d in list(expected.items())})
    assert set(pairs) == set(expected)
    for key, d in expected.items():
        np.testing.assert_allclose(pairs[key], d, rtol=0, atol=1e-14)
    # without periodicity only the pair 3 <-> 4 remains
    open_nl = find_neighbours(x, 0.03)
    np.testing.assert_array_equal(open_nl.counts(), [0, 0, 0, 1, 1, 0, 0, 0])


def test_periodic_only_some_axes():
    box = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    x = np.array([[0.01, 0.01, 0.01], [0.99, 0.01, 0.01], [0.01, 0.99, 0.01], [0.01, 0.01, 0.99]])
    nl = find_neighbours(x, 0.03, periodic=[True, False, True], box=box)
    assert_matches_brute_force(nl, x, 0.03, 2.0, [True, False, True], box)
    np.testing.assert_array_equal(nl.counts(), [2, 2, 0, 2])  # 1 <-> 3 across x and z; 2 open in y


@pytest.mark.parametrize("ratio", [1.0, 3.5 / 3.0, 4.0 / 3.0, 5.0])
def test_periodic_box_length_at_and_above_minimum(ratio):
    # a box of exactly 3 kappa max(h) is allowed (three cells per periodic axis)
    kappa, h = 2.0, 0.125
    length = 3.0 * kappa * h * ratio
    rng = np.random.default_rng(9)
    x = rng.random((300, 2)) * length
    box = ([0.0, 0.0], [length, length])
    nl = find_neighbours(x, h, periodic=[True, True], box=box)
    assert_matches_brute_force(nl, x, h, kappa, [True, True], box)


def test_periodic_box_of_minimum_length_rounding():
    h = 0.35
    length = 3.0 * (2.0 * h)  # 2.0999999999999996 == fl(3 * rc): accepted as >= 3 rc
    assert not length < 3.0 * (2.0 * h) and length / (2.0 * h) < 3.0
    x = np.array([[0.0], [length - 0.5]])  # 0.5 apart through the wrap, rc = 0.7
    box = ([0.0], [length])
    nl = find_neighbours(x, h, periodic=[True], box=box)
    assert_matches_brute_force(nl, x, h, 2.0, [True], box)


def test_periodic_particles_outside_box_on_open_axis_are_fine():
    box = ([0.0, 0.0], [1.0, 1.0])
    x = np.array([[0.1, -5.0], [0.95, -5.0], [0.5, 7.0]])
    nl = find_neighbours(x, 0.1, periodic=[True, False], box=box)
    assert_matches_brute_force(nl, x, 0.1, 2.0, [True, False], box)
    np.testing.assert_array_equal(nl.counts(), [1, 1, 0])


def test_box_is_ignored_without_periodic_axes():
    x = np.random.default_rng(1).random((50, 2)) * 3.0
    a = find_neighbours(x, 0.2, box=([0.0, 0.0], [1.0, 1.0]))
    b = find_neighbours(x, 0.2)
    np.testing.assert_array_equal(a.indices, b.indices)


# ------------------------------------------------------- errors for periodic/box


def test_periodic_without_box_is_an_error():
    with pytest.raises(InputError, match="box"):
        find_neighbours(np.full((10, 2), 0.5), 0.01, periodic=[True, False])


@pytest.mark.parametrize("shrink", [0.999, 0.5])
def test_periodic_box_too_small_is_an_error(shrink):
    kappa, h = 2.0, 0.1
    length = 3.0 * kappa * h * shrink
    x = np.full((4, 2), 0.1 * length)
    with pytest.raises(InputError, match="box"):
        find_neighbours(x, h, support=kappa, periodic=[False, True], box=([0, 0], [length, length]))
    # the bound uses the largest h
    hv = np.array([0.01, 0.01, 0.01, h])
    with pytest.raises(InputError, match="box"):
        find_neighbours(x, hv, support=kappa, periodic=[True, True], box=([0, 0], [length, length]))


@pytest.mark.parametrize(
    "point", [[1.0, 0.5], [1.2, 0.5], [-1e-12, 0.5], [0.5, 1.0], [0.5, -0.1]], ids=str
)
def test_periodic_particle_outside_box_is_an_error(point):
    x = np.array([[0.5, 0.5], point])
    with pytest.raises(InputError, match="points"):
        find_neighbours(x, 0.05, periodic=[True, True], box=([0.0, 0.0], [1.0, 1.0]))


def test_periodic_particle_exactly_at_lo_is_fine():
    x = np.array([[0.0, 0.0], [0.999, 0.5]])
    box = ([0.0, 0.0], [1.0, 1.0])
    nl = find_neighbours(x, 0.05, periodic=[True, True], box=box)
    assert_matches_brute_force(nl, x, 0.05, 2.0, [True, True], box)


def test_box_of_wrong_shape_is_an_input_error():
    with pytest.raises(InputError, match="box"):
        find_neighbours(
            np.full((5, 3), 0.25), 0.01, periodic=[True, False, False], box=([0, 0], [1, 1])
        )


# --------------------------------------------------------- exactly at cut-off


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_pairs_exactly_at_cutoff_are_excluded(dim):
    # integer lattice, h = 0.5, kappa = 2: the nearest neighbours are at r == 1.0 == kappa h
    x = _lattice((6,) * dim, 1.0)
    nl = find_neighbours(x, 0.5)
    assert_matches_brute_force(nl, x, 0.5)
    np.testing.assert_array_equal(nl.indices, np.arange(len(x)))  # self only
    # one ulp more and every nearest neighbour is in
    h = np.nextafter(0.5, 1.0)
    nl = find_neighbours(x, h)
    assert_matches_brute_force(nl, x, h)
    idx = _lattice((6,) * dim, 1)
    interior = np.all((idx > 0) & (idx < 5), axis=1)
    assert np.all(nl.counts()[interior] == 2 * dim)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_cutoff_ties_on_half_integer_lattice(dim):
    # spacing 0.5, h = 0.75: rc = 1.5 and r^2 = (a^2 + b^2 + c^2)/4 is exact, so the
    # pairs with a^2 + b^2 + c^2 == 9, e.g. (2, 2, 1), lie exactly on the cut-off.
    x = _lattice((9,) * dim, 0.5)
    nl = find_neighbours(x, 0.75)
    assert_matches_brute_force(nl, x, 0.75)
    offsets = _lattice((7,) * dim, 1, origin=-3)
    expected_interior = int(np.count_nonzero((offsets**2).sum(axis=1) < 9)) - 1
    idx = _lattice((9,) * dim, 1)
    centre = int(np.flatnonzero(np.all(idx == 4, axis=1))[0])
    assert nl.counts()[centre] == expected_interior
    assert np.all(nl.r < 1.5)


def test_cutoff_ties_with_variable_h():
    # h in {0.25, 0.5, 1.0}: rc_ij = h_i + h_j takes the values 0.5 ... 2.0, all
    # hit exactly by integer distances for some pairs.
    rng = np.random.default_rng(4)
    x = _lattice((12, 12), 0.5)
    h = rng.choice([0.25, 0.5, 1.0], len(x))
    nl = find_neighbours(x, h)
    assert_matches_brute_force(nl, x, h)
    # exact integer arithmetic, x = k / 2: r^2 = |dk|^2 / 4 < (h_i + h_j)^2
    # <=> 4 |dk|^2 < (4 h_i + 4 h_j)^2
    k = np.rint(x * 2).astype(np.int64)
    k2 = ((k[:, None] - k[None]) ** 2).sum(-1)
    s4 = np.rint(4 * h).astype(np.int64)  # 4 h in {1, 2, 4}
    strict = 4 * k2 < (s4[:, None] + s4[None]) ** 2
    ties = 4 * k2 == (s4[:, None] + s4[None]) ** 2
    assert np.count_nonzero(ties) > 100  # plenty of pairs exactly at the cut-off
    assert np.count_nonzero(strict) == nl.nnz
    np.testing.assert_array_equal(np.nonzero(strict)[1], nl.indices)


def test_periodic_pairs_exactly_at_cutoff_across_faces():
    # 8 x 8 integer lattice in a periodic box of 8: particles 0 and 7 are 1.0 apart through
    # the wrap, equal to the cut-off 2 * 0.5: excluded; one ulp more of h and every particle
    # has exactly 2d neighbours, faces included.
    for d in (1, 2, 3):
        x = _lattice((8,) * d, 1.0)
        box = ([0.0] * d, [8.0] * d)
        per = [True] * d
        nl = find_neighbours(x, 0.5, periodic=per, box=box)
        assert_matches_brute_force(nl, x, 0.5, 2.0, per, box)
        assert nl.nnz == len(x)
        h = np.nextafter(0.5, 1.0)
        nl = find_neighbours(x, h, periodic=per, box=box)
        assert_matches_brute_force(nl, x, h, 2.0, per, box)
        assert np.all(nl.counts() == 2 * d)
        assert np.all(np.isin(np.abs(nl.dx), [0.0, 1.0]))


# ------------------------------------------------------------------ degenerate


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_single_particle(dim):
    x = np.full((1, dim), 0.25)
    nl = find_neighbours(x, 0.1)
    np.testing.assert_array_equal(nl.indptr, [0, 1])
    np.testing.assert_array_equal(nl.indices, [0])
    np.testing.assert_array_equal(nl.dx, np.zeros((1, dim)))
    np.testing.assert_array_equal(nl.r, [0.0])
    box = ([0.0] * dim, [1.0] * dim)
    nl = find_neighbours(x, 0.1, periodic=[True] * dim, box=box)
    np.testing.assert_array_equal(nl.indices, [0])
    np.testing.assert_array_equal(nl.r, [0.0])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_all_particles_coincident(dim):
    n = 40
    x = np.full((n, dim), -3.5)
    nl = find_neighbours(x, 1e-3)
    assert_matches_brute_force(nl, x, 1e-3)
    assert nl.nnz == n * n
    assert np.all(nl.r == 0.0) and np.all(nl.dx == 0.0)
    box = ([-4.0] * dim, [-3.0] * dim)
    nl = find_neighbours(x, 1e-2, periodic=[True] * dim, box=box)
    assert nl.nnz == n * n


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_sparse_cloud_with_small_h(dim):
    # far more cells than particles: the cell-count cap enlarges cells on open axes
    rng = np.random.default_rng(50 + dim)
    x = rng.uniform(0.0, 1e4, (60, dim))
    x = np.concatenate([x, x[:10] + 1e-4 * rng.standard_normal((10, dim))])  # close partners
    h = 1e-4
    nl = find_neighbours(x, h)
    assert_matches_brute_force(nl, x, h)
    assert nl.counts().sum() > 0


def test_sparse_cloud_with_a_periodic_axis():
    rng = np.random.default_rng(8)
    x = np.column_stack([rng.random(40), rng.uniform(0, 1e6, 40)])
    partners = x[:5] + np.array([1e-4, 0.0])
    x = np.concatenate([x, partners])
    x[:, 0] %= 1.0
    box = ([0.0, 0.0], [1.0, 1e6])
    nl = find_neighbours(x, 1e-3, periodic=[True, False], box=box)
    assert_matches_brute_force(nl, x, 1e-3, 2.0, [True, False], box)


def test_line_of_points_in_2d_and_3d():
    # strongly anisotropic extents: 2000 points on the x axis, then on a skew line in 3D
    t = np.linspace(0.0, 1000.0, 2001)  # spacing 0.5
    x2 = np.column_stack([t, np.zeros_like(t)])
    nl = find_neighbours(x2, 0.4)  # rc = 0.8: the two adjacent points
    assert_matches_brute_force(nl, x2, 0.4)
    assert np.all(nl.counts()[1:-1] == 2) and nl.counts()[0] == nl.counts()[-1] == 1
    x3 = np.column_stack([1e-6 * np.sin(t), t, 1e-3 * t])
    nl = find_neighbours(x3, 0.6)
    assert_matches_brute_force(nl, x3, 0.6)
    assert np.all(nl.counts()[2:-2] == 4)


def test_sparse_cloud_in_a_fully_periodic_box_terminates():
    # many cells per periodic axis but few particles: must not loop forever (subprocess)
    _run_isolated(
        "nl = find_neighbours(np.array([[0.1, 0.1], [0.5, 0.5]]), 1e-3, "
        "periodic=[True, True], box=([0.0, 0.0], [1.0, 1.0]))\n"
        "assert nl.indices.tolist() == [0, 1]"
    )


# ----------------------------------------------------- isolated (crash / hang) runs

_PRELUDE = """
import numpy as np
from isph.errors import InputError
from isph.neighbours import find_neighbours
find_neighbours(np.random.rand(20, 3), 0.1)  # compile (or load the cache) before the clock
print("ready", flush=True)
"""


def _run_isolated(code: str, seconds: float = 3.0) -> str:
    """Run `code` after the prelude in a fresh interpreter (a segfault or an endless loop
    must not take the test session with it); fail on a crash, an exception or a hang."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _PRELUDE + textwrap.dedent(code)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first = proc.stdout.readline()  # waits for numba to compile/load, however long
        assert first.strip() == "ready", proc.communicate(timeout=60)
        proc.wait(timeout=seconds)  # outputs are small: no pipe can fill up
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"find_neighbours did not return within {seconds} s")
    out, err = proc.stdout.read(), proc.stderr.read()  # read() keeps readline's buffer
    proc.stdout.close()
    proc.stderr.close()
    assert proc.returncode == 0, f"exit status {proc.returncode}\n{err[-2000:]}"
    return out


@pytest.mark.parametrize(
    ("points", "h", "periodic"),
    [("[[0.1], [0.5]]", 1e-7, "[True]"), ("[[0.1, 0.1], [0.5, 0.5]]", 1e-4, "[True, True]")],
    ids=["1d-periodic", "2d-all-periodic"],
)
def test_sparse_periodic_cloud_beyond_cell_cap_terminates(points, h, periodic):
    d = periodic.count("True")
    _run_isolated(
        f"""
        x = np.array({points})
        nl = find_neighbours(x, {h}, periodic={periodic}, box=([0.0] * {d}, [1.0] * {d}))
        assert nl.indices.tolist() == [0, 1], nl.indices
        """
    )


def test_extreme_extent_to_h_ratio():
    _run_isolated(
        """
        x = np.array([[0.0, 0.0, 0.0], [1e10, 1e10, 1e10]])
        nl = find_neighbours(x, 1e-10)
        assert nl.indptr.tolist() == [0, 1, 2], nl.indptr
        assert nl.indices.tolist() == [0, 1], nl.indices
        """
    )


@pytest.mark.parametrize("box", ["([0.0, 0.0], [np.nan, 1.0])", "([0.0, 0.0], [np.inf, 1.0])"])
def test_non_finite_box_is_an_input_error(box):
    out = _run_isolated(
        f"""
        try:
            find_neighbours(np.random.rand(5, 2) * 0.5, 0.01, periodic=[True, False], box={box})
        except InputError as e:
            print("InputError:", e)
        """
    )
    assert "InputError" in out and "box" in out.split("InputError:", 1)[1]


# ------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "points",
    [
        np.array([[0.0, np.nan], [1.0, 1.0]]),
        np.array([[0.0, 0.0], [np.inf, 1.0]]),
        np.array([[-np.inf], [0.0]]),
    ],
    ids=["nan", "inf", "-inf"],
)
def test_non_finite_points_are_rejected(points):
    with pytest.raises(InputError, match="points"):
        find_neighbours(points, 0.1)


@pytest.mark.parametrize(
    "points",
    [np.zeros((5, 4)), np.zeros((0, 2)), np.zeros((2, 2, 2)), np.zeros((3, 0)), 1.0],
    ids=["d=4", "n=0", "3-d array", "d=0", "scalar"],
)
def test_badly_shaped_points_are_rejected(points):
    with pytest.raises(InputError, match="points"):
        find_neighbours(points, 0.1)


@pytest.mark.parametrize(
    "h",
    [0.0, -0.1, np.nan, np.inf, [0.1, 0.0, 0.1], [0.1, np.nan, 0.1], [0.1, 0.1], np.ones((3, 1))],
    ids=["zero", "negative", "nan", "inf", "one-zero", "one-nan", "short", "2-d"],
)
def test_bad_h_is_rejected(h):
    with pytest.raises(InputError, match="h"):
        find_neighbours(np.zeros((3, 2)), h)


@pytest.mark.parametrize("periodic", [[True], [True, False, True], True, [[True, False]]], ids=str)
def test_periodic_of_wrong_length_is_rejected(periodic):
    with pytest.raises(InputError, match="periodic"):
        find_neighbours(np.zeros((3, 2)), 0.1, periodic=periodic, box=([0, 0], [1, 1]))


@pytest.mark.parametrize("support", [0.0, -2.0, np.nan, np.inf])
def test_bad_support_is_rejected(support):
    with pytest.raises(InputError, match="support"):
        find_neighbours(np.zeros((3, 2)), 0.1, support=support)


def test_input_errors_are_value_errors():
    assert issubclass(InputError, ValueError)
    with pytest.raises(ValueError):
        find_neighbours(np.zeros((3, 2)), -1.0)


# --------------------------------------------------------- property (Hypothesis)


@st.composite
def clouds(draw):
    d = draw(st.integers(1, 3))
    n = draw(st.integers(1, 60))
    support = draw(st.sampled_from([1.0, 2.0, 3.0]) | st.floats(0.5, 3.0))
    h0 = draw(st.floats(0.01, 0.3))
    if draw(st.booleans()):
        h = np.full(n, h0)
    else:
        h = h0 * np.array(draw(st.lists(st.floats(0.25, 1.0), min_size=n, max_size=n)))
    per = np.array(draw(st.lists(st.booleans(), min_size=d, max_size=d)))
    rc = support * float(h.max())
    lo = np.array(draw(st.lists(st.floats(-2.0, 2.0), min_size=d, max_size=d)))
    stretch = np.array(draw(st.lists(st.floats(1.0, 4.0), min_size=d, max_size=d)))
    hi = lo + 3.0 * rc * stretch
    for a in range(d):
        # the module's own test of the box length (a box just at 3 rc is allowed)
        while hi[a] - lo[a] < 3.0 * rc:
            hi[a] = np.nextafter(hi[a], np.inf)
    layout = draw(st.sampled_from(["random", "lattice", "cluster"]))
    if layout == "lattice":  # spacing tied to the cut-off: many near-ties
        spacing = rc * draw(st.sampled_from([0.5, 1.0 / 3.0, 1.0, 0.7]))
        k = np.array(
            draw(st.lists(st.integers(0, 12), min_size=n * d, max_size=n * d)), dtype=float
        ).reshape(n, d)
        x = lo + k * spacing
    else:
        u = np.array(
            draw(st.lists(st.floats(0.0, 1.0, exclude_max=True), min_size=n * d, max_size=n * d))
        ).reshape(n, d)
        if layout == "cluster":
            u = 0.5 + (u - 0.5) * 0.05
        x = lo + u * (hi - lo)
    # periodic axes need every particle in [lo, hi)
    for a in np.flatnonzero(per):
        length = hi[a] - lo[a]
        x[:, a] = lo[a] + np.mod(x[:, a] - lo[a], length)
        x[x[:, a] >= hi[a], a] = lo[a]
    return x, h, support, per, (lo, hi)


@settings(
    max_examples=400,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(clouds())
def test_property_matches_brute_force(cloud):
    x, h, support, per, box = cloud
    nl = find_neighbours(x, h, support=support, periodic=per, box=box)
    assert_matches_brute_force(nl, x, h, support, per, box)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("periodic", [False, True])
def test_pairs_of_particles_kept_apart_are_left_out(dim, periodic):
    """`apart` (a scene's walls): the brute-force pairs less those between two apart
    particles, self pairs kept; rows still sorted and symmetric."""
    rng = np.random.default_rng(11 + dim)
    x = rng.uniform(0.0, 1.0, (400, dim))
    apart = rng.uniform(size=400) < 0.6
    per = [periodic] + [False] * (dim - 1)
    box = ((0.0,) * dim, (1.0,) * dim) if periodic else None
    nl = find_neighbours(x, 0.09, periodic=per if periodic else None, box=box, apart=apart)
    assert_matches_brute_force(nl, x, 0.09, periodic=per if periodic else None, box=box,
                               apart=apart)  # fmt: skip
    full = find_neighbours(x, 0.09, periodic=per if periodic else None, box=box)
    assert nl.nnz < full.nnz
    with pytest.raises(InputError, match="apart"):
        find_neighbours(x, 0.09, apart=apart[:-1])


def _full_lists(monkeypatch):
    """The step's neighbour search with the wall-wall pairs listed (as before they
    were left out)."""
    import isph.flow.projection.step as step
    from isph.kernels import get_kernel

    def every_pair(ps, scene, periodic):
        box = (scene.lo, scene.hi) if periodic is not None else None
        support = get_kernel(scene.kernel).support
        return find_neighbours(ps.x, scene.h, support=support, periodic=periodic, box=box)

    monkeypatch.setattr(step, "_neighbours", every_pair)


def _walled_scenes():
    from test_moving_solids import couette
    from test_solids import DISK, boxed, sloped_tank
    from tiny_scenes import oscillating_lid, poiseuille

    from isph.apps.scenes import dam_break

    return {
        "lid-driven, shifted, relaxed": lambda: oscillating_lid(),
        "periodic channel": lambda: poiseuille(),
        "cylinder in a box": lambda: boxed(DISK),
        "free surface over a slope and an obstacle": lambda: sloped_tank(obstacle=True),
        "turning solid": lambda: couette(12, 1.0),
        "3D dam break": lambda: dam_break.make_scene(5, 1.0, dim=3),
    }


@pytest.mark.parametrize("name", ["lid-driven, shifted, relaxed", "periodic channel",
                                  "cylinder in a box", "free surface over a slope and an obstacle",
                                  "turning solid", "3D dam break"])  # fmt: skip
def test_the_step_reads_no_wall_wall_pair(name, monkeypatch):
    """The step leaves the pairs between two wall particles out of its neighbour list
    (a quarter of a 3D tank's active pairs; its peak memory 1324 -> 1214 MB at 64,000
    fluid particles): five steps of every kind of walled scene are bitwise the steps
    with them listed."""
    import warnings

    from isph.flow.simulation import Simulation

    make = _walled_scenes()[name]
    runs = []
    for full in (False, True):
        with monkeypatch.context() as m:
            if full:
                _full_lists(m)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                sim = Simulation(make())
            for _ in range(5):
                sim.step()
            runs.append(sim.particles)
    new, old = runs
    for field in ("x", "v", "p"):
        np.testing.assert_array_equal(getattr(new, field), getattr(old, field))
