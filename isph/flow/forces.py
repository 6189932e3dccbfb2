"""The force and moment the fluid exerts on every solid, and the solids' surfaces.

Each solid's surface is its exact boundary where the shape has one
(:meth:`isph.shapes.Shape.boundary`: a box, disk, polygon or mesh), else the zero
level of its signed distance contoured on a grid of dx / 2 (pyvista) with the
vertices moved onto the surface (:func:`surface_mesh`: segments in 2D, triangles in
3D; written beside the frames for ParaView).  The force is the surface integral of
the traction,

    F = sum_c (-p(x_c) n_c + mu (dw/dn)(x_c)) A_c,    M = sum_c (x_c - x_0) x dF_c,

over the cells c (centre x_c, the cell's own outward normal n_c, length or area A_c;
x_0 the centroid of the surface).  p(x_c) is the linear least-squares fit of the
fluid pressures within 2h of x_c, evaluated on the surface (exact for a hydrostatic
pressure: on the closed polygon of an exact boundary a submerged body feels rho g V
to round-off, Archimedes).  dw/dn is the one-sided second-order difference
(4 w(x_c + dx n) - w(x_c + 2 dx n)) / (2 dx) of quadratic fits of w = u - u_rigid,
the fluid velocity less the solid's rigid velocity: w = 0 on a no-slip wall, so
(grad w)^T n = 0 there and mu dw/dn is the whole viscous traction (a rigid motion has
no strain); exact for a Poiseuille profile.  A cell no fluid reaches (dry, or beyond
the fluid) feels nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..particles import ParticleSet
from ..shapes import Shape
from .solids import Solid

__all__ = [
    "SurfaceQuadrature",
    "polynomial_fit",
    "solid_forces",
    "surface_mesh",
    "surface_quadrature",
]


@dataclass(frozen=True)
class SurfaceQuadrature:
    """A solid's surface as cells: centres (m, d), outward normals (m, d), lengths or
    areas (m,), and the reference point of the moment (d,)."""

    points: np.ndarray
    normals: np.ndarray
    weights: np.ndarray
    centre: np.ndarray


def surface_mesh(shape: Shape, lo: np.ndarray, hi: np.ndarray, dx: float):
    """The surface of `shape` as a pyvista PolyData (lines in 2D, triangles in 3D):
    its exact boundary where it has one (:meth:`~isph.shapes.Shape.boundary`, cells of
    dx / 2), else the zero level of its signed distance inside [lo, hi] (padded by
    2 dx) contoured on a grid of dx / 2, the vertices moved onto the surface."""
    import pyvista as pv

    exact = shape.boundary(0.5 * dx)
    if exact is not None:
        v, cells = exact
        pts = np.column_stack([v, np.zeros(v.shape[0])]) if v.shape[1] == 2 else v
        packed = np.column_stack([np.full(cells.shape[0], cells.shape[1]), cells]).ravel()
        if cells.shape[1] == 2:
            return pv.PolyData(pts, lines=packed)
        return pv.PolyData(pts, faces=packed)
    d = shape.dim
    s_lo, s_hi = shape.bounds()
    a = np.maximum(np.asarray(s_lo, float), lo) - 2 * dx
    b = np.minimum(np.asarray(s_hi, float), hi) + 2 * dx
    step = 0.5 * dx
    counts = np.maximum(np.ceil((b - a) / step).astype(int) + 1, 2)
    dims = (*counts, 1) if d == 2 else tuple(counts)
    spacing = (step, step, step) if d == 3 else (step, step, 1.0)
    origin = (*a, 0.0) if d == 2 else tuple(a)
    grid = pv.ImageData(dimensions=dims, spacing=spacing, origin=origin)
    grid["phi"] = shape.signed_distance(grid.points[:, :d])
    mesh = grid.contour([0.0], scalars="phi")
    if d == 3:
        mesh = mesh.triangulate()
    if mesh.n_points:
        pts = mesh.points.copy()
        pts[:, :d] = shape.closest_point(pts[:, :d])
        mesh.points = pts
    return mesh


def surface_quadrature(
    shape: Shape, lo: np.ndarray, hi: np.ndarray, dx: float
) -> SurfaceQuadrature:
    """The cells of :func:`surface_mesh` with their centres in the domain [lo, hi) as a
    quadrature of the surface."""
    d = shape.dim
    mesh = surface_mesh(shape, lo, hi, dx)
    if mesh.n_cells == 0:
        z = np.zeros((0, d))
        return SurfaceQuadrature(z, z, np.zeros(0), np.zeros(d))
    if d == 2:
        seg = _segments(mesh.lines)
        p0, p1 = mesh.points[seg[:, 0], :2], mesh.points[seg[:, 1], :2]
        centres, weights = 0.5 * (p0 + p1), np.linalg.norm(p1 - p0, axis=1)
    else:
        tri = mesh.faces.reshape(-1, 4)[:, 1:]
        a, b, c = (mesh.points[tri[:, i]] for i in range(3))
        centres = (a + b + c) / 3.0
        weights = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    # the part in the domain (a periodic period exactly: the contour's grid has cell
    # edges on lo); the rest is never wetted
    keep = (weights > 0) & ((centres >= lo) & (centres < hi)).all(axis=1)
    centres, weights = centres[keep], weights[keep]
    # each cell's own normal (a chord's, a facet's: the closed polygon or polyhedron
    # then integrates a linear pressure exactly), turned outward by the shape's
    if d == 2:
        t = (p1 - p0)[keep]
        normals = np.column_stack([t[:, 1], -t[:, 0]])
    else:
        normals = np.cross(b - a, c - a)[keep]
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    normals *= np.where((normals * shape.normal(centres)).sum(axis=1) < 0, -1.0, 1.0)[:, None]
    centre = np.average(centres, axis=0, weights=weights)
    return SurfaceQuadrature(centres, normals, weights, centre)


def _segments(lines: np.ndarray) -> np.ndarray:
    """The 2-point segments (m, 2) of a VTK lines array ([n, i0, ..., i_{n-1}, n, ...]:
    a contour's polylines may hold more than two points)."""
    out, i = [], 0
    while i < lines.size:
        n = int(lines[i])
        ids = lines[i + 1 : i + 1 + n]
        out.append(np.column_stack([ids[:-1], ids[1:]]))
        i += n + 1
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


def polynomial_fit(
    probes: np.ndarray,
    x: np.ndarray,
    values: np.ndarray,
    radius: float,
    tree: cKDTree | None = None,
    order: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """The weighted least-squares polynomial (`order` 1 or 2) of `values` (n, k) at the
    points x (n, d) within `radius` of each probe, evaluated at the probe:
    (fits (m, k), reached (m,)).

    Weights (1 - r/R)^4 (1 + 4 r/R) (Wendland C2).  A probe with fewer than two
    points more than the basis, an ill-conditioned fit (condition > 1e8) or a value
    beyond its points' range by more than their span takes the fit one order lower
    (order 0: the weighted mean); one with no point gets 0 and reached = False.
    """
    d = probes.shape[1]
    values = values.reshape(values.shape[0], -1)
    m, k = probes.shape[0], values.shape[1]
    out = np.zeros((m, k))
    if x.shape[0] == 0 or m == 0:
        return out, np.zeros(m, dtype=bool)
    tree = cKDTree(x) if tree is None else tree
    most = max(1, int(tree.query_ball_point(probes, radius, return_length=True).max()))
    dist, idx = tree.query(probes, k=most, distance_upper_bound=radius)
    dist, idx = dist.reshape(m, most), idx.reshape(m, most)
    near = np.isfinite(dist)
    reached = near.any(axis=1)
    idx = np.where(near, idx, 0)
    q = np.where(near, dist / radius, 1.0)
    w = (1 - q) ** 4 * (1 + 4 * q)  # 0 where there is no neighbour
    r = (x[idx] - probes[:, None, :]) / radius
    terms = [np.ones((m, most, 1))] + ([r] if order >= 1 else [])
    if order == 2:
        a, b = np.triu_indices(d)
        terms.append(r[..., a] * r[..., b])
    basis = np.concatenate(terms, axis=2)
    A = np.einsum("mj,mja,mjb->mab", w, basis, basis)
    rhs = np.einsum("mj,mja,mjk->mak", w, basis, values[idx])
    mean = rhs[:, 0] / np.maximum(w.sum(axis=1), np.finfo(float).tiny)[:, None]
    ok = (near.sum(axis=1) >= basis.shape[2] + 2) & (np.linalg.cond(A) < 1e8)
    out[:] = mean
    if ok.any():
        out[ok] = np.linalg.solve(A[ok], rhs[ok])[:, 0]
        # a fit far outside its data's range (nearly collinear points: a thin jet) is
        # refused too
        vals = values[idx]
        lo = np.where(near[..., None], vals, np.inf).min(axis=1)
        hi = np.where(near[..., None], vals, -np.inf).max(axis=1)
        lo[~reached], hi[~reached] = 0.0, 0.0  # no point: nothing fitted (out = 0)
        span = np.maximum(hi - lo, np.abs(hi) + np.abs(lo)) + np.finfo(float).tiny
        wild = ((out < lo - span) | (out > hi + span)).any(axis=1)
        ok &= ~wild
        out[wild] = mean[wild]
    if order > 0 and not ok.all():
        lower = polynomial_fit(probes[~ok], x, values, radius, tree, order=order - 1)[0]
        out[~ok] = lower
    return out, reached


def solid_forces(
    ps: ParticleSet,
    solids: Sequence[Solid],
    quadratures: Sequence[SurfaceQuadrature],
    h: float,
    dx: float,
    mu: float,
    rigid: Sequence[Callable[[np.ndarray], np.ndarray] | None] | None = None,
) -> dict[str, float]:
    """Each solid's pressure and viscous force and their moment about its surface
    centroid: ``{"<label>.pressure.x": ..., "<label>.viscous.x": ..., "<label>.moment"
    (2D; ".moment.x/y/z" in 3D)}`` (see the module docstring).  `rigid[k]`: the
    velocity field of solid k's rigid motion, x (n, d) -> (n, d) (None or absent: at
    rest); the traction is mu d(u - u_rigid)/dn (a rigid motion has no strain, and
    u - u_rigid vanishes on the wall: a rotating body's own shear is not its stress)."""
    f = ps.fluid
    x, p, v = ps.x[f], ps.p[f], ps.v[f]
    tree = cKDTree(x) if x.shape[0] else None
    radius = 2.0 * h
    axes = "xyz"[: ps.dim]
    out: dict[str, float] = {}
    for k, (solid, quad) in enumerate(zip(solids, quadratures, strict=True)):
        label = solid.label(k)
        n, w = quad.normals, quad.weights
        pressure = np.zeros((w.size, ps.dim))
        viscous = np.zeros((w.size, ps.dim))
        if tree is not None and w.size:
            ps_fit, wet = polynomial_fit(quad.points, x, p, radius, tree)
            pressure = np.where(wet[:, None], -ps_fit[:, :1] * n, 0.0) * w[:, None]
            if mu > 0:
                p1, p2 = quad.points + dx * n, quad.points + 2 * dx * n
                u1, r1 = polynomial_fit(p1, x, v, radius, tree, order=2)
                u2, r2 = polynomial_fit(p2, x, v, radius, tree, order=2)
                motion = rigid[k] if rigid is not None else None
                if motion is not None:
                    u1, u2 = u1 - motion(p1), u2 - motion(p2)
                dudn = (4 * u1 - u2) / (2 * dx)
                viscous = np.where((wet & r1 & r2)[:, None], mu * dudn, 0.0) * w[:, None]
        lever = quad.points - quad.centre if w.size else np.zeros((0, ps.dim))
        for name, part in (("pressure", pressure), ("viscous", viscous)):
            for a, axis in enumerate(axes):
                out[f"{label}.{name}.{axis}"] = float(part[:, a].sum())
        total = pressure + viscous
        if ps.dim == 2:
            torque = lever[:, 0] * total[:, 1] - lever[:, 1] * total[:, 0]
            out[f"{label}.moment"] = float(torque.sum())
        else:
            m = np.cross(lever, total).sum(axis=0) if w.size else np.zeros(3)
            for a, axis in enumerate(axes):
                out[f"{label}.moment.{axis}"] = float(m[a])
    return out
