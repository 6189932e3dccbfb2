"""The shapes (isph.shapes) against independent references: brute-force distances to
densely sampled surfaces, inside tests from matplotlib's Path (polygons), scipy's
Delaunay (convex meshes) and the closed forms, finite differences of the distance."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull, Delaunay, cKDTree

from isph.errors import InputError, UnknownNameError
from isph.geometry import lattice
from isph.shapes import (
    SHAPES,
    Box,
    Cylinder,
    Difference,
    HalfPlane,
    Intersection,
    Polygon,
    Sphere,
    TriangleMesh,
    Union,
    shape_from_dict,
)

RNG = np.random.default_rng(7)
CONCAVE = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (1.0, 0.8), (0.0, 2.0)]


def sphere_mesh(n: int = 400, radius: float = 1.0) -> TriangleMesh:
    """The convex hull of Fibonacci points on a sphere, faces turned outward one by one."""
    k = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    pts = radius * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi),
                             np.cos(phi)], axis=1)  # fmt: skip
    faces = ConvexHull(pts).simplices.copy()
    a, b, c = (pts[faces[:, i]] for i in range(3))
    inward = (np.cross(b - a, c - a) * a).sum(axis=1) < 0
    faces[inward] = faces[inward][:, ::-1]
    return TriangleMesh(pts, faces)


def _segment_samples(p: np.ndarray, q: np.ndarray, h: float) -> np.ndarray:
    out = []
    for a, b in zip(p, q, strict=True):
        m = max(2, int(np.ceil(np.linalg.norm(b - a) / h)) + 1)
        out.append(a + np.linspace(0, 1, m)[:, None] * (b - a))
    return np.concatenate(out)


def _triangle_samples(v: np.ndarray, f: np.ndarray, h: float) -> np.ndarray:
    out = []
    for tri in v[f]:
        m = max(2, int(np.ceil(max(np.linalg.norm(tri[1] - tri[0]),
                                   np.linalg.norm(tri[2] - tri[0])) / h)))  # fmt: skip
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = i + j <= m
        s, t = i[keep] / m, j[keep] / m
        out.append(tri[0] + s[:, None] * (tri[1] - tri[0]) + t[:, None] * (tri[2] - tri[0]))
    return np.concatenate(out)


def _box_samples(lo, hi, h):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = lattice(lo - h, hi + h, h / 4)  # a fine grid, kept on the faces
    pts = np.clip(pts, lo, hi)
    on = (np.isclose(pts, lo) | np.isclose(pts, hi)).any(axis=1)
    return pts[on]


def _sphere_samples(c, r, h):
    c = np.asarray(c, float)
    if c.size == 2:
        t = np.linspace(0, 2 * np.pi, int(2 * np.pi * r / h) + 1)
        return c + r * np.stack([np.cos(t), np.sin(t)], axis=1)
    n = int(4 * np.pi * r**2 / h**2)
    k = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    return c + r * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi),
                             np.cos(phi)], axis=1)  # fmt: skip


def _cylinder_samples(h):
    """The capped cylinder of CASES: centre 0, axis (1, 1, 0)/sqrt 2, R = 0.5, L = 1.5."""
    a = np.array([1.0, 1.0, 0.0]) / 2**0.5
    e1, e2 = np.array([0.0, 0.0, 1.0]), np.cross(a, [0.0, 0.0, 1.0])
    t = np.linspace(0, 2 * np.pi, int(2 * np.pi * 0.5 / h) + 1)
    z = np.linspace(-0.75, 0.75, int(1.5 / h) + 1)
    ring = np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2
    side = (0.5 * ring[:, None, :] + z[None, :, None] * a).reshape(-1, 3)
    rr = np.linspace(0, 0.5, int(0.5 / h) + 1)
    disc = (rr[:, None, None] * ring[None, :, :]).reshape(-1, 3)
    return np.concatenate([side, disc + 0.75 * a, disc - 0.75 * a])


H = 0.004  # the sampling of the reference surfaces (2D); 3D coarser
CASES = {
    "box 2D": (Box((0.0, 0.0), (1.0, 0.5)), lambda: _box_samples((0, 0), (1, 0.5), H),
               lambda x: ((x >= 0) & (x <= [1.0, 0.5])).all(axis=1), H),
    "disk": (Sphere((0.2, -0.1), 0.7), lambda: _sphere_samples((0.2, -0.1), 0.7, H),
             lambda x: np.linalg.norm(x - [0.2, -0.1], axis=1) < 0.7, H),
    "concave polygon": (Polygon(CONCAVE),
                        lambda: _segment_samples(np.array(CONCAVE),
                                                 np.roll(CONCAVE, -1, axis=0), H),
                        lambda x: MplPath(np.array(CONCAVE)).contains_points(x), H),
    "box 3D": (Box((0.0, 0.0, 0.0), (1.0, 0.5, 0.8)),
               lambda: _box_samples((0, 0, 0), (1, 0.5, 0.8), 0.02),
               lambda x: ((x >= 0) & (x <= [1.0, 0.5, 0.8])).all(axis=1), 0.02),
    "sphere": (Sphere((0.0, 0.0, 0.0), 0.8), lambda: _sphere_samples((0, 0, 0), 0.8, 0.01),
               lambda x: np.linalg.norm(x, axis=1) < 0.8, 0.01),
    "capped cylinder": (Cylinder((0.0, 0.0, 0.0), (1.0, 1.0, 0.0), 0.5, 1.5),
                        lambda: _cylinder_samples(0.01), None, 0.01),
    "mesh sphere": (sphere_mesh(), None, None, 0.01),
}  # fmt: skip


def _reference(name):
    shape, samples, inside, h = CASES[name]
    if name == "mesh sphere":
        samples = _triangle_samples(shape.vertices, shape.faces, h)
        hull = Delaunay(shape.vertices)
        inside = lambda x: hull.find_simplex(x) >= 0  # noqa: E731
    elif name == "capped cylinder":
        a = np.array([1.0, 1.0, 0.0]) / 2**0.5

        def inside(x):
            z = x @ a
            return (np.abs(z) < 0.75) & (np.linalg.norm(x - z[:, None] * a, axis=1) < 0.5)
    else:
        samples = samples()
    if callable(samples):
        samples = samples()
    return shape, samples, inside, h


def _probe(shape, n=600):
    lo, hi = shape.bounds()
    pad = 0.3 * (hi - lo).max()
    return lo - pad + RNG.random((n, shape.dim)) * (hi - lo + 2 * pad)


@pytest.mark.parametrize("name", list(CASES))
def test_distance_closest_point_and_normal_match_the_sampled_surface(name: str) -> None:
    shape, samples, inside, h = _reference(name)
    x = _probe(shape)
    q = shape.query(x)
    brute, _ = cKDTree(samples).query(x)
    # the sampled surface is within h of every surface point: brute - h <= |phi| <= brute
    assert np.all(np.abs(q.distance) <= brute + 1e-12)
    assert np.all(np.abs(q.distance) >= brute - h)
    away = np.abs(q.distance) > h  # the sign of points on the surface is either
    assert np.array_equal(q.distance[away] < 0, inside(x[away]))
    assert np.allclose(np.linalg.norm(x - q.closest, axis=1), np.abs(q.distance), atol=1e-12)
    assert np.abs(shape.signed_distance(q.closest)).max() < 1e-9
    assert np.allclose(np.linalg.norm(q.normal, axis=1), 1.0)
    # the normal is the gradient of phi where phi is smooth (off the surface, off kinks)
    eps = 1e-6
    grad = np.stack([(shape.signed_distance(x + eps * e) - shape.signed_distance(x - eps * e))
                     / (2 * eps) for e in np.eye(shape.dim)], axis=1)  # fmt: skip
    smooth = np.abs(np.linalg.norm(grad, axis=1) - 1.0) < 1e-4
    assert smooth.mean() > 0.8
    assert np.allclose(grad[smooth & away], q.normal[smooth & away], atol=1e-4)


def test_the_normal_on_the_surface_is_the_outward_face_normal() -> None:
    square = Polygon([(0, 0), (0, 1), (1, 1), (1, 0)])  # clockwise: turned
    on = np.array([[0.5, 0.0], [1.0, 0.3], [0.5, 1.0], [0.0, 0.7]])
    assert np.allclose(square.normal(on), [[0, -1], [1, 0], [0, 1], [-1, 0]])
    assert np.allclose(square.signed_distance(on), 0.0)
    floor = HalfPlane((0.0, 1.0), (-1.0, 1.0))  # inclined at 45 degrees
    assert np.allclose(floor.signed_distance([[0.0, 2.0], [1.0, 1.0]]), [2**-0.5, -(2**-0.5)])
    assert np.allclose(floor.normal([[3.0, 3.0]]), [[-(2**-0.5), 2**-0.5]])
    mesh = sphere_mesh(200)
    a, b, c = (mesh.vertices[mesh.faces[:, i]] for i in range(3))
    centroid = (a + b + c) / 3
    assert np.all((mesh.normal(centroid) * centroid).sum(axis=1) > 0)  # outward


def test_infinite_cylinder_and_combinations() -> None:
    cyl = Cylinder((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), 0.5)
    x = RNG.normal(size=(200, 3))
    rho = np.linalg.norm(x[:, :2], axis=1)
    assert np.allclose(cyl.signed_distance(x), rho - 0.5)
    a, b = Sphere((0.0, 0.0), 1.0), Box((0.5, -0.25), (2.0, 0.25))
    x = _probe(a | b, 2000)
    inside_a, inside_b = a.contains(x), b.contains(x)
    assert np.array_equal((a | b).contains(x), inside_a | inside_b)
    assert np.array_equal((a & b).contains(x), inside_a & inside_b)
    assert np.array_equal((a - b).contains(x), inside_a & ~inside_b)
    # exact where the nearest surface point belongs to the combination
    samples = np.concatenate(
        [_sphere_samples((0, 0), 1.0, H), _box_samples((0.5, -0.25), (2, 0.25), H)]
    )
    union_surface = samples[(a.signed_distance(samples) > -1e-9)
                            & (b.signed_distance(samples) > -1e-9)]  # fmt: skip
    out = ~(a | b).contains(x)
    brute, _ = cKDTree(union_surface).query(x[out])
    d = (a | b).signed_distance(x[out])
    assert np.all(d <= brute + 1e-12) and np.all(d >= brute - H)
    # the difference's normal on the cut's surface points into the cut
    assert np.allclose((a - b).normal([[0.75, 0.2]]), [[0.0, -1.0]])
    assert np.allclose((a - b).normal([[0.55, 0.0]]), [[1.0, 0.0]])
    assert isinstance(a | b, Union) and isinstance(a & b, Intersection)
    assert isinstance(a - b, Difference)


def test_fill_keeps_the_lattice_points_inside() -> None:
    disk = Sphere((0.5, 0.5), 0.3)
    pts = disk.fill(0.02, (0.0, 0.0))
    grid = lattice((0.0, 0.0), (1.0, 1.0), 0.02)
    expected = grid[np.linalg.norm(grid - 0.5, axis=1) < 0.3]
    assert np.allclose(np.sort(pts, axis=0), np.sort(expected, axis=0))
    assert abs(pts.shape[0] * 0.02**2 - np.pi * 0.09) < 2 * np.pi * 0.3 * 0.02
    box = Box((0.0, 0.0), (1.0, 0.6))
    assert np.allclose(box.fill(0.1, (0.0, 0.0)), lattice((0.0, 0.0), (1.0, 0.6), 0.1))
    floor = HalfPlane((0.0, 0.3), (0.0, -1.0))  # everything above y = 0.3
    above = floor.fill(0.1, (0.0, 0.0), window=((0.0, 0.0), (1.0, 1.0)))
    assert above.shape == (70, 2) and above[:, 1].min() == pytest.approx(0.35)
    with pytest.raises(InputError, match="unbounded shape needs a window"):
        floor.fill(0.1, (0.0, 0.0))


def test_a_mesh_file_reads_with_meshio(tmp_path) -> None:
    import meshio

    mesh = sphere_mesh(150, radius=0.5)
    x = RNG.normal(size=(300, 3)) * 0.5
    for suffix in ("stl", "obj", "ply", "vtk"):
        path = tmp_path / f"ball.{suffix}"
        meshio.write(path, meshio.Mesh(mesh.vertices, [("triangle", mesh.faces)]))
        read = TriangleMesh.read(path)
        assert np.allclose(read.signed_distance(x), mesh.signed_distance(x), atol=1e-6), suffix
        assert shape_from_dict(read.to_dict()).faces.shape == mesh.faces.shape


def test_round_trip_through_plain_data() -> None:
    shapes = [
        Box((0.0, 0.0), (1.0, 2.0)),
        Sphere((0.0, 0.0, 1.0), 0.5),
        HalfPlane((0.0, 0.0), (1.0, 1.0)),
        Cylinder((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.2, 1.0),
        Polygon(CONCAVE),
        Box((0.0, 0.0), (2.0, 1.0)) - Sphere((1.0, 0.5), 0.2) | Polygon(CONCAVE),
    ]
    for s in shapes:
        assert shape_from_dict(s.to_dict()) == s
    mesh = sphere_mesh(60)
    again = shape_from_dict(mesh.to_dict())
    x = RNG.normal(size=(50, 3))
    assert np.allclose(again.signed_distance(x), mesh.signed_distance(x))
    assert set(SHAPES.names()) >= {"box", "sphere", "half_plane", "cylinder", "polygon",
                                   "mesh", "union", "intersection", "difference"}  # fmt: skip


def test_bad_shapes_are_refused_by_name() -> None:
    with pytest.raises(UnknownNameError, match="valid shape names are: box, sphere"):
        shape_from_dict({"shape": "torus"})
    with pytest.raises(InputError, match="unknown key 'r'; valid keys are: centre, radius"):
        shape_from_dict({"shape": "sphere", "centre": [0, 0], "r": 1})
    with pytest.raises(InputError, match="sphere radius must be a finite number > 0"):
        Sphere((0.0, 0.0), 0.0)
    with pytest.raises(InputError, match=r"polygon edges \d and \d cross"):
        Polygon([(0, 0), (2, 2), (2, 0), (0, 1)])
    with pytest.raises(InputError, match="box: lo < hi"):
        Box((0.0, 0.0), (0.0, 1.0))
    mesh = sphere_mesh(40)
    with pytest.raises(InputError, match="mesh: the mesh is not closed"):
        TriangleMesh(mesh.vertices, mesh.faces[1:])
    flipped = mesh.faces.copy()
    flipped[0] = flipped[0][::-1]
    with pytest.raises(InputError, match="not consistently oriented"):
        TriangleMesh(mesh.vertices, flipped)
    with pytest.raises(InputError, match=r"x must be an \(n, 2\) array"):
        Sphere((0.0, 0.0), 1.0).signed_distance(np.zeros((3, 3)))
    with pytest.raises(InputError, match="non-finite"):
        Sphere((0.0, 0.0), 1.0).signed_distance([[np.nan, 0.0]])
    with pytest.raises(InputError, match="different dimensions"):
        Sphere((0.0, 0.0), 1.0) | Sphere((0.0, 0.0, 0.0), 1.0)
    with pytest.raises(InputError, match="cannot be read"):
        TriangleMesh.read("/nonexistent/ball.stl")
