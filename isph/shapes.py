"""Shapes: the regions a scene's fluid and solids occupy.

A shape answers one question for a set of points x: its signed distance phi(x)
(negative inside), the closest point on its surface and the outward unit normal
there (:meth:`Shape.query`).  Primitives: :class:`Box`, :class:`Sphere` (a disk in
2D), :class:`Cylinder` (3D, infinite or capped), :class:`HalfPlane` (any inclined
wall), :class:`Polygon` (2D, concave allowed) and :class:`TriangleMesh` (3D, a
closed mesh read with meshio: STL, OBJ, PLY, VTK ...); combined with ``|``
(:class:`Union`), ``&`` (:class:`Intersection`) and ``-`` (:class:`Difference`).

Distances of the combinations follow the usual constructive rules [1]_:
phi = min(phi_a, phi_b) for a union, max for an intersection, max(phi_a, -phi_b)
for a difference.  They are exact where the nearest surface point belongs to the
combination (a union outside, an intersection inside) and elsewhere bound the
true distance from below in magnitude (the closest point is then the nearest
part's): filling a solid to a depth with them takes at most a few more points.

The sign of a mesh comes from its generalised winding number [2]_ (robust to the
round-off of a mesh's vertices), its closest point from the point-triangle
regions of [3]_.

A shape is plain data: :meth:`Shape.to_dict` and :func:`shape_from_dict` write
and read it (``{"shape": "sphere", "centre": [0, 0], "radius": 1}``), names from
:data:`SHAPES`.

References
----------
.. [1] S. F. Frisken, R. N. Perry, A. P. Rockwood, T. R. Jones, "Adaptively sampled
   distance fields", SIGGRAPH 2000, 249-254 (CSG on distance fields).
.. [2] A. Jacobson, L. Kavan, O. Sorkine-Hornung, "Robust inside-outside segmentation
   using generalized winding numbers", ACM Trans. Graph. 32 (2013) 33; the solid
   angle of a triangle: A. Van Oosterom, J. Strackee, IEEE Trans. Biomed. Eng. 30
   (1983) 125-126.
.. [3] C. Ericson, *Real-Time Collision Detection*, Morgan Kaufmann (2005), 5.1.5.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .errors import InputError
from .registry import Registry

__all__ = [
    "SHAPES",
    "Box",
    "Cylinder",
    "Difference",
    "HalfPlane",
    "Intersection",
    "Polygon",
    "Query",
    "Shape",
    "Sphere",
    "Transformed",
    "TriangleMesh",
    "Union",
    "rotation_2d",
    "shape_from_dict",
]

#: point-triangle (or point-edge) pairs evaluated at once: bounds the work arrays
CHUNK = 1 << 21


@dataclass(frozen=True)
class Query:
    """A shape's answer for n points: signed distance (n,), negative inside; the
    closest surface point (n, d); the outward unit normal there (n, d)."""

    distance: np.ndarray
    closest: np.ndarray
    normal: np.ndarray


class Shape(ABC):
    """A region of space given by its signed distance (see the module docstring)."""

    #: the name in :data:`SHAPES`
    kind: ClassVar[str] = ""
    dim: int

    @abstractmethod
    def _query(self, x: np.ndarray) -> Query:
        """The query of checked points x (n, dim)."""

    @abstractmethod
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of a box holding the shape (entries may be infinite)."""

    def to_dict(self) -> dict[str, Any]:
        """Plain data that :func:`shape_from_dict` turns back into this shape (here:
        a dataclass shape's fields, vectors as lists)."""
        fields = {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}
        return {"shape": self.kind, **fields}

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Shape:
        """The shape of :meth:`to_dict`'s fields (here: a dataclass shape's)."""
        fields = dataclasses.fields(cls)
        required = [f.name for f in fields if f.default is dataclasses.MISSING]
        optional = tuple(f.name for f in fields if f.name not in required)
        _keys(cls, params, *required, optional=optional)
        return cls(**{k: _tupled(v) for k, v in params.items()})

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The surface as cells of about `spacing`: (vertices (m, d), cells (k, d)
        vertex indices: segments in 2D, triangles in 3D, ordered so that the cell
        normal points out), or None where the shape has no exact one (then the zero
        level of phi is contoured: :func:`isph.flow.forces.surface_mesh`)."""
        return None

    def query(self, x: object) -> Query:
        """Signed distance, closest surface point and outward normal at points x (n, d)."""
        return self._query(_points(x, self.dim))

    def signed_distance(self, x: object) -> np.ndarray:
        """phi(x), (n,): negative inside, zero on the surface."""
        return self.query(x).distance

    def closest_point(self, x: object) -> np.ndarray:
        """The surface point nearest each x, (n, d)."""
        return self.query(x).closest

    def normal(self, x: object) -> np.ndarray:
        """The outward unit normal at the surface point nearest each x, (n, d)."""
        return self.query(x).normal

    def contains(self, x: object) -> np.ndarray:
        """phi(x) < 0, (n,) bool."""
        return self.signed_distance(x) < 0.0

    def fill(
        self, dx: float, origin: Sequence[float], window: tuple[Any, Any] | None = None
    ) -> np.ndarray:
        """The points origin + (k + 1/2) dx (a cell-centred lattice) inside the shape.

        Parameters
        ----------
        dx : float
            The lattice spacing.
        origin : sequence of float
            A corner of the lattice's cells (the scene domain's lo).
        window : (lo, hi), optional
            Only points in this box (required for an unbounded shape).
        """
        if not (isinstance(dx, int | float) and dx > 0 and math.isfinite(dx)):
            raise InputError(f"dx must be a finite number > 0; got {dx!r}")
        o = np.asarray(origin, dtype=np.float64)
        lo, hi = self.bounds()
        if window is not None:
            lo = np.maximum(lo, np.asarray(window[0], dtype=np.float64))
            hi = np.minimum(hi, np.asarray(window[1], dtype=np.float64))
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise InputError(f"{self.kind}: an unbounded shape needs a window to fill")
        first = np.ceil((lo - o) / dx - 0.5 - 1e-9)
        last = np.floor((hi - o) / dx - 0.5 + 1e-9)
        if (last < first).any():
            return np.zeros((0, self.dim))
        axes = [o[a] + (np.arange(first[a], last[a] + 1) + 0.5) * dx for a in range(self.dim)]
        grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
        return grid[self._query(grid).distance < 0.0]

    def __or__(self, other: Shape) -> Union:
        return Union((self, other))

    def __and__(self, other: Shape) -> Intersection:
        return Intersection((self, other))

    def __sub__(self, other: Shape) -> Difference:
        return Difference(self, other)


SHAPES: Registry[type[Shape]] = Registry("shape")


def shape_from_dict(data: Mapping[str, Any]) -> Shape:
    """The shape a :meth:`Shape.to_dict` mapping describes (``"shape"`` names it)."""
    if not isinstance(data, Mapping) or "shape" not in data:
        raise InputError(f"a shape must be a mapping with a 'shape' name; got {data!r}")
    cls = SHAPES.get(data["shape"])
    params = {k: v for k, v in data.items() if k != "shape"}
    try:
        return cls.from_params(params)  # type: ignore[attr-defined]
    except TypeError as exc:
        raise InputError(f"shape {data['shape']!r}: {exc}") from None


# --- checks ------------------------------------------------------------------------


def _points(x: object, dim: int) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.ndim == 1 and p.size == dim:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != dim:
        raise InputError(f"x must be an (n, {dim}) array of points; got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("x holds non-finite coordinates")
    return p


def _vector(name: str, value: object, dims: Sequence[int] = (2, 3)) -> tuple[float, ...]:
    v = np.asarray(value, dtype=np.float64)
    if v.ndim != 1 or v.size not in dims or not np.isfinite(v).all():
        sizes = " or ".join(map(str, dims))
        raise InputError(f"{name} must be {sizes} finite numbers; got {value!r}")
    return tuple(float(t) for t in v)


def _positive(name: str, value: object) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a finite number > 0; got {value!r}")
    return float(value)


def _unit(name: str, value: object, dim: int) -> np.ndarray:
    v = np.asarray(_vector(name, value, (dim,)))
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise InputError(f"{name} must not be zero")
    return v if abs(n - 1.0) < 1e-14 else v / n  # a unit vector read back stays the same


def _directions(r: np.ndarray, dist: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """r / dist, `fallback` where dist = 0."""
    out = np.empty_like(r)
    zero = dist == 0.0
    out[~zero] = r[~zero] / dist[~zero, None]
    out[zero] = fallback
    return out


# --- primitives -----------------------------------------------------------------------


def _box_query(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Query:
    """The box [lo, hi]: outside, the clipped point; inside or on, the nearest face."""
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    q = np.abs(x - centre) - half
    beyond = np.maximum(q, 0.0)
    out = np.sqrt((beyond**2).sum(axis=1))
    phi = out + np.minimum(q.max(axis=1), 0.0)
    closest = np.clip(x, lo, hi)
    normal = np.zeros_like(x)
    outside = out > 0.0
    normal[outside] = (x[outside] - closest[outside]) / out[outside, None]
    rows = np.flatnonzero(~outside)
    axis = q[rows].argmax(axis=1)  # the face the point is nearest
    side = np.where(x[rows, axis] >= centre[axis], 1.0, -1.0)
    closest[rows, axis] = centre[axis] + side * half[axis]
    normal[rows, axis] = side
    return Query(phi, closest, normal)


@dataclass(frozen=True)
class Box(Shape):
    """The box [lo, hi] (axis-aligned)."""

    kind: ClassVar[str] = "box"
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    def __post_init__(self) -> None:
        lo, hi = _vector("box lo", self.lo), _vector("box hi", self.hi)
        if len(lo) != len(hi) or not all(b > a for a, b in zip(lo, hi, strict=True)):
            raise InputError(f"box: lo < hi on every axis needed; got lo={lo}, hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.lo)

    def _query(self, x: np.ndarray) -> Query:
        return _box_query(x, np.asarray(self.lo), np.asarray(self.hi))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.lo), np.asarray(self.hi)

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        if self.dim == 3:
            return None
        (x0, y0), (x1, y1) = self.lo, self.hi
        return _closed_polyline(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), spacing)


@dataclass(frozen=True)
class Sphere(Shape):
    """The ball |x - centre| < radius (a disk in 2D)."""

    kind: ClassVar[str] = "sphere"
    centre: tuple[float, ...]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vector("sphere centre", self.centre))
        object.__setattr__(self, "radius", _positive("sphere radius", self.radius))

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.centre)

    def _query(self, x: np.ndarray) -> Query:
        r = x - np.asarray(self.centre)
        dist = np.sqrt((r**2).sum(axis=1))
        unit = _directions(r, dist, np.eye(self.dim)[0])
        return Query(dist - self.radius, np.asarray(self.centre) + self.radius * unit, unit)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(self.centre)
        return c - self.radius, c + self.radius

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        if self.dim == 3:
            return None
        m = max(32, int(np.ceil(2 * np.pi * self.radius / spacing)))  # area within 0.7 %
        t = 2 * np.pi * np.arange(m) / m
        v = np.asarray(self.centre) + self.radius * np.column_stack([np.cos(t), np.sin(t)])
        k = np.arange(m)
        return v, np.column_stack([k, np.roll(k, -1)])


@dataclass(frozen=True)
class HalfPlane(Shape):
    """The half-space (x - point) . normal < 0: solid on the side opposite `normal`
    (a floor at y = 0 is ``HalfPlane((0, 0), (0, 1))``; any inclination)."""

    kind: ClassVar[str] = "half_plane"
    point: tuple[float, ...]
    normal_vector: tuple[float, ...]

    def __post_init__(self) -> None:
        p = _vector("half_plane point", self.point)
        object.__setattr__(self, "point", p)
        n = _unit("half_plane normal_vector", self.normal_vector, len(p))
        object.__setattr__(self, "normal_vector", tuple(float(t) for t in n))

    @property
    def dim(self) -> int:  # type: ignore[override]
        return len(self.point)

    def _query(self, x: np.ndarray) -> Query:
        n = np.asarray(self.normal_vector)
        phi = (x - np.asarray(self.point)) @ n
        return Query(phi, x - phi[:, None] * n, np.broadcast_to(n, x.shape).copy())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(self.dim, -np.inf), np.full(self.dim, np.inf)


@dataclass(frozen=True)
class Cylinder(Shape):
    """A 3D circular cylinder of `radius` about the line through `centre` along
    `axis`; capped at +-length / 2 along the axis from `centre` (None: infinite)."""

    kind: ClassVar[str] = "cylinder"
    centre: tuple[float, float, float]
    axis: tuple[float, float, float]
    radius: float
    length: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vector("cylinder centre", self.centre, (3,)))
        a = _unit("cylinder axis", self.axis, 3)
        object.__setattr__(self, "axis", tuple(float(t) for t in a))
        object.__setattr__(self, "radius", _positive("cylinder radius", self.radius))
        if self.length is not None:
            object.__setattr__(self, "length", _positive("cylinder length", self.length))

    dim: ClassVar[int] = 3  # type: ignore[misc]

    def _query(self, x: np.ndarray) -> Query:
        a = np.asarray(self.axis)
        r = x - np.asarray(self.centre)
        z = r @ a
        radial = r - z[:, None] * a
        rho = np.sqrt((radial**2).sum(axis=1))
        er = _directions(radial, rho, _perpendicular(a))
        if self.length is None:
            phi, crho, cz = rho - self.radius, np.full_like(rho, self.radius), z
            nrho, nz = np.ones_like(rho), np.zeros_like(rho)
        else:  # the rectangle |rho| <= R, |z| <= L / 2 in the plane through the axis
            half = np.array([self.radius, 0.5 * self.length])
            q2 = _box_query(np.stack([rho, z], axis=1), -half, half)
            phi, crho, cz = q2.distance, q2.closest[:, 0], q2.closest[:, 1]
            nrho, nz = q2.normal[:, 0], q2.normal[:, 1]
        closest = np.asarray(self.centre) + cz[:, None] * a + crho[:, None] * er
        normal = nrho[:, None] * er + nz[:, None] * a
        return Query(phi, closest, normal)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.length is None:
            return np.full(3, -np.inf), np.full(3, np.inf)
        a, c = np.asarray(self.axis), np.asarray(self.centre)
        # the caps' discs: extent along each axis e is R sqrt(1 - a_e^2) about the cap centres
        disc = self.radius * np.sqrt(np.clip(1.0 - a**2, 0.0, 1.0))
        ends = np.stack([c - 0.5 * self.length * a, c + 0.5 * self.length * a])
        return ends.min(axis=0) - disc, ends.max(axis=0) + disc


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector a."""
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    p = e - (e @ a) * a
    return p / np.linalg.norm(p)


def _keys(cls: type, params: Mapping[str, Any], *required: str, optional: tuple = ()) -> None:
    """Refuse unknown or missing keys of a shape's plain data."""
    valid = (*required, *optional)
    unknown = [k for k in params if k not in valid]
    if unknown:
        raise InputError(f"shape {cls.kind!r}: unknown key {unknown[0]!r}; valid keys are: "
                         + ", ".join(valid))  # fmt: skip
    missing = [k for k in required if k not in params]
    if missing:
        raise InputError(f"shape {cls.kind!r} is missing {missing}")


def _plain(value: Any) -> Any:
    """Tuples as lists, recursively (JSON's arrays)."""
    return [_plain(v) for v in value] if isinstance(value, tuple | list) else value


def _tupled(value: Any) -> Any:
    """Lists as tuples, recursively (a dataclass shape's fields)."""
    return tuple(_tupled(v) for v in value) if isinstance(value, list | tuple) else value


# --- polygon (2D) and triangle mesh (3D) ------------------------------------------------


def _nearest_on_segments(x: np.ndarray, p: np.ndarray, e: np.ndarray):
    """For points x (n, d) and segments p + t e (m), the nearest segment k (n,),
    the closest point (n, d) and its distance (n,)."""
    n = x.shape[0]
    best = np.full(n, np.inf)
    k = np.zeros(n, dtype=np.int64)
    closest = np.zeros_like(x)
    ee = np.maximum((e**2).sum(axis=1), np.finfo(float).tiny)
    step = max(1, CHUNK // max(1, p.shape[0]))
    for s in range(0, n, step):
        xs = x[s : s + step]
        t = np.clip(np.einsum("nmd,md->nm", xs[:, None, :] - p, e) / ee, 0.0, 1.0)
        c = p + t[..., None] * e
        d2 = ((xs[:, None, :] - c) ** 2).sum(axis=2)
        j = d2.argmin(axis=1)
        rows = np.arange(xs.shape[0])
        best[s : s + step], k[s : s + step] = d2[rows, j], j
        closest[s : s + step] = c[rows, j]
    return k, closest, np.sqrt(best)


def _signed_query(x, closest, dist, inside, surface_normal) -> Query:
    """Signed distance and outward normal from the unsigned nearest point, the
    inside test and the normal of the nearest facet (used on the surface itself)."""
    sign = np.where(inside, -1.0, 1.0)
    normal = _directions((x - closest) * sign[:, None], dist, np.zeros(x.shape[1]))
    on = dist <= 1e-12 * max(1.0, float(np.abs(x).max(initial=0.0)))
    normal[on] = surface_normal[on]
    return Query(sign * dist, closest, normal)


@dataclass(frozen=True)
class Polygon(Shape):
    """A simple polygon (2D; concave allowed, not self-intersecting) through
    `vertices` in order (either orientation; closed implicitly)."""

    kind: ClassVar[str] = "polygon"
    vertices: tuple[tuple[float, float], ...]
    dim: ClassVar[int] = 2  # type: ignore[misc]

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.isfinite(v).all():
            raise InputError(f"polygon vertices must be (m >= 3, 2) finite numbers; got {v.shape}")
        area = 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        if area == 0.0:
            raise InputError("polygon vertices enclose no area")
        if area < 0:  # counter-clockwise: the outward normal of edge (dx, dy) is (dy, -dx)
            v = v[::-1]
        crossing = _self_intersection(v)
        if crossing is not None:
            raise InputError(f"polygon edges {crossing[0]} and {crossing[1]} cross")
        object.__setattr__(self, "vertices", tuple(map(tuple, v.tolist())))

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.asarray(self.vertices)
        e = np.roll(p, -1, axis=0) - p
        outward = np.stack([e[:, 1], -e[:, 0]], axis=1)
        return p, e, outward / np.linalg.norm(outward, axis=1)[:, None]

    def _query(self, x: np.ndarray) -> Query:
        p, e, outward = self._arrays()
        k, closest, dist = _nearest_on_segments(x, p, e)
        return _signed_query(x, closest, dist, _even_odd(x, p, e), outward[k])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v = np.asarray(self.vertices)
        return v.min(axis=0), v.max(axis=0)

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        return _closed_polyline(np.asarray(self.vertices), spacing)


def _closed_polyline(corners: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed polygon through `corners` (counter-clockwise) with each edge cut into
    pieces of at most `spacing`: (vertices, segments)."""
    pts = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        m = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing)))
        pts.append(a + np.arange(m)[:, None] / m * (b - a))
    v = np.concatenate(pts)
    k = np.arange(v.shape[0])
    return v, np.column_stack([k, np.roll(k, -1)])


def _even_odd(x: np.ndarray, p: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The crossing-number test of points x (n, 2) against the closed polygon p, e."""
    inside = np.zeros(x.shape[0], dtype=bool)
    q = p + e
    for (px, py), (qx, qy) in zip(p, q, strict=True):
        cross = (py > x[:, 1]) != (qy > x[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            at = px + (x[:, 1] - py) * (qx - px) / (qy - py)
        inside ^= cross & (x[:, 0] < at)
    return inside


def _self_intersection(v: np.ndarray) -> tuple[int, int] | None:
    """A pair of non-adjacent edges of the closed polygon v that meet, or None."""
    m = v.shape[0]
    a, b = v, np.roll(v, -1, axis=0)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))  # fmt: skip

    for i in range(m):
        j = np.arange(i + 2, m)
        j = j[(j + 1) % m != i]  # the last edge is adjacent to the first
        if j.size == 0:
            continue
        o1, o2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
        o3, o4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
        hit = (o1 != o2) & (o3 != o4)
        if hit.any():
            return i, int(j[np.argmax(hit)])
    return None


class TriangleMesh(Shape):
    """A closed, consistently oriented triangle mesh (3D) as a solid.

    Parameters
    ----------
    vertices : (nv, 3) array
    faces : (nf, 3) int array
        Either orientation (turned outward here).  The mesh must be closed: every
        edge shared by exactly two faces, traversed once each way.
    path : str, optional
        The file it was read from (:meth:`read`), kept for :meth:`to_dict`.
    """

    kind: ClassVar[str] = "mesh"
    dim: ClassVar[int] = 3  # type: ignore[misc]

    def __init__(self, vertices: object, faces: object, path: str | None = None) -> None:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        name = path or "mesh"
        if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
            raise InputError(f"{name}: vertices must be (n, 3) finite numbers; got {v.shape}")
        integer = np.issubdtype(f.dtype, np.integer)
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 4 or not integer:
            raise InputError(f"{name}: faces must be (m >= 4, 3) vertex indices; got {f.shape}")
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise InputError(f"{name}: faces index vertices outside 0..{v.shape[0] - 1}")
        v, f = _merged(v, f.astype(np.int64))
        _check_closed(f, name)
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0
        if volume == 0.0:
            raise InputError(f"{name}: the mesh encloses no volume")
        if volume < 0:
            f = f[:, ::-1].copy()
        self.vertices, self.faces, self.path = v, f, path
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        self._a, self._ab, self._ac = a, b - a, c - a
        cross = np.cross(b - a, c - a)
        self._normals = cross / np.linalg.norm(cross, axis=1)[:, None]

    @classmethod
    def read(cls, path: str | Path) -> TriangleMesh:
        """A mesh file's triangles (any format meshio reads: STL, OBJ, PLY, VTK, ...)."""
        import meshio

        try:
            with warnings.catch_warnings():  # meshio's ASCII-STL size test overflows, harmlessly
                warnings.simplefilter("ignore", RuntimeWarning)
                mesh = meshio.read(path)
        except Exception as exc:  # meshio raises several types for unreadable files
            raise InputError(f"shape mesh {str(path)!r} cannot be read: {exc}") from None
        tri = [c.data for c in mesh.cells if c.type == "triangle"]
        if not tri:
            raise InputError(f"shape mesh {str(path)!r} holds no triangles")
        return cls(mesh.points[:, :3], np.concatenate(tri), path=str(path))

    def _query(self, x: np.ndarray) -> Query:
        k, closest, dist = _nearest_on_triangles(x, self._a, self._ab, self._ac)
        inside = np.abs(_winding_number(x, self._a, self._ab, self._ac)) > 0.5
        return _signed_query(x, closest, dist, inside, self._normals[k])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        return self.vertices, self.faces

    def to_dict(self) -> dict[str, Any]:
        if self.path is not None:
            return {"shape": self.kind, "path": self.path}
        return {"shape": self.kind, "vertices": self.vertices.tolist(),
                "faces": self.faces.tolist()}  # fmt: skip

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> TriangleMesh:
        if "path" in params:
            _keys(cls, params, "path")
            return cls.read(params["path"])
        _keys(cls, params, "vertices", "faces")
        return cls(params["vertices"], params["faces"])

    def __repr__(self) -> str:
        return f"TriangleMesh({self.faces.shape[0]} faces, path={self.path!r})"


def _merged(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices equal to round-off (1e-9 of the extent) merged: STL repeats them per face."""
    scale = max(float(np.ptp(v, axis=0).max()), np.finfo(float).tiny)
    key = np.rint((v - v.min(axis=0)) / (1e-9 * scale)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return v[first], inverse.ravel()[f]


def _check_closed(f: np.ndarray, name: str) -> None:
    """Every directed edge once and its reverse once: closed and consistently oriented."""
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    if (directed[:, 0] == directed[:, 1]).any():
        raise InputError(f"{name}: a face repeats a vertex (degenerate triangle)")
    pairs, count = np.unique(directed, axis=0, return_counts=True)
    if (count > 1).any():
        raise InputError(f"{name}: the mesh is not consistently oriented (or an edge has "
                         "more than two faces)")  # fmt: skip
    forward = {tuple(e) for e in pairs.tolist()}
    open_edges = [e for e in forward if (e[1], e[0]) not in forward]
    if open_edges:
        raise InputError(f"{name}: the mesh is not closed ({len(open_edges)} edges with one "
                         f"face, e.g. between vertices {open_edges[0]})")  # fmt: skip


def _nearest_on_triangles(x, a, ab, ac):
    """For points x (n, 3) and triangles (a, a + ab, a + ac) (m), the nearest triangle
    (n,), the closest point (n, 3) and its distance (n,) (Ericson's regions [3])."""
    n = x.shape[0]
    k = np.zeros(n, dtype=np.int64)
    closest = np.zeros_like(x)
    best = np.full(n, np.inf)
    step = max(1, CHUNK // max(1, a.shape[0]))
    for s in range(0, n, step):
        xs = x[s : s + step]
        c = _closest_on_triangles(xs[:, None, :], a, ab, ac)
        d2 = ((xs[:, None, :] - c) ** 2).sum(axis=2)
        j = d2.argmin(axis=1)
        rows = np.arange(xs.shape[0])
        k[s : s + step], best[s : s + step], closest[s : s + step] = j, d2[rows, j], c[rows, j]
    return k, closest, np.sqrt(best)


def _closest_on_triangles(p, a, ab, ac):
    """The closest point of every triangle to every point (broadcast (n, m, 3))."""

    def dot(u, w):
        return (u * w).sum(axis=-1)

    ap = p - a
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = ap - ab
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = ap - ac
    d5, d6 = dot(ab, cp), dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        denom = 1.0 / (va + vb + vc)
    # barycentric weights (v on ab, w on ac) of each region, in Ericson's order
    conditions = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
    ]
    zero, one = np.zeros_like(d1), np.ones_like(d1)
    v = np.select(conditions, [zero, one, t_ab, zero, zero, 1.0 - t_bc], vb * denom)
    w = np.select(conditions, [zero, zero, zero, one, t_ac, t_bc], vc * denom)
    return a + v[..., None] * ab + w[..., None] * ac


def _winding_number(x, a, ab, ac):
    """The generalised winding number of the surface about each point x (n,):
    the sum of the triangles' solid angles over 4 pi (Van Oosterom & Strackee)."""
    out = np.zeros(x.shape[0])
    step = max(1, CHUNK // max(1, a.shape[0]))
    for s in range(0, x.shape[0], step):
        ra = a - x[s : s + step, None, :]
        rb, rc = ra + ab, ra + ac
        la, lb, lc = (np.sqrt((r**2).sum(axis=-1)) for r in (ra, rb, rc))
        det = (ra * np.cross(rb, rc)).sum(axis=-1)
        den = (la * lb * lc + (ra * rb).sum(axis=-1) * lc + (ra * rc).sum(axis=-1) * lb
               + (rb * rc).sum(axis=-1) * la)  # fmt: skip
        out[s : s + step] = 2.0 * np.arctan2(det, den).sum(axis=1) / (4.0 * np.pi)
    return out


# --- placement -------------------------------------------------------------------------


class Transformed(Shape):
    """`base` moved rigidly: x = R X + b for its points X (R a rotation, (d, d)).

    A solid's shape at time t under a prescribed motion
    (:mod:`isph.flow.physics.moving_solids`), or a shape placed at an angle.
    """

    kind: ClassVar[str] = "transformed"

    def __init__(self, base: Shape, rotation: object, translation: object) -> None:
        R = np.asarray(rotation, dtype=np.float64)
        b = np.asarray(translation, dtype=np.float64)
        d = base.dim
        if R.shape != (d, d) or not np.allclose(R @ R.T, np.eye(d), atol=1e-10):
            raise InputError(f"transformed: rotation must be a ({d}, {d}) rotation matrix")
        if b.shape != (d,) or not np.isfinite(b).all():
            raise InputError(f"transformed: translation must be {d} finite numbers")
        self.base, self.rotation, self.translation = base, R, b

    @property
    def dim(self) -> int:  # type: ignore[override]
        return self.base.dim

    def _query(self, x: np.ndarray) -> Query:
        q = self.base._query((x - self.translation) @ self.rotation)  # R^T (x - b), row-wise
        R, b = self.rotation, self.translation
        return Query(q.distance, q.closest @ R.T + b, q.normal @ R.T)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.base.bounds()
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            return np.full(self.dim, -np.inf), np.full(self.dim, np.inf)
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"))
        corners = corners.reshape(self.dim, -1).T @ self.rotation.T + self.translation
        return corners.min(axis=0), corners.max(axis=0)

    def boundary(self, spacing: float) -> tuple[np.ndarray, np.ndarray] | None:
        exact = self.base.boundary(spacing)
        if exact is None:
            return None
        v, cells = exact
        return v @ self.rotation.T + self.translation, cells

    def to_dict(self) -> dict[str, Any]:
        return {
            "shape": self.kind,
            "base": self.base.to_dict(),
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
        }

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Transformed:
        _keys(cls, params, "base", "rotation", "translation")
        return cls(shape_from_dict(params["base"]), params["rotation"], params["translation"])

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, Transformed) and other.base == self.base
                and np.array_equal(other.rotation, self.rotation)
                and np.array_equal(other.translation, self.translation))  # fmt: skip

    __hash__ = None  # type: ignore[assignment]


def rotation_2d(angle: float) -> np.ndarray:
    """The 2D rotation by `angle` (radians, counter-clockwise)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# --- combinations ---------------------------------------------------------------------


class _Combination(Shape):
    """Parts combined through their distances (see the module docstring)."""

    #: +1: the part of least distance answers (union); -1: the greatest (intersection)
    pick: ClassVar[int] = 1

    def __init__(self, parts: Sequence[Shape]) -> None:
        parts = tuple(parts)
        if len(parts) < 2 or not all(isinstance(p, Shape) for p in parts):
            raise InputError(f"{self.kind}: needs two or more shapes; got {parts!r}")
        dims = {p.dim for p in parts}
        if len(dims) != 1:
            raise InputError(f"{self.kind}: the shapes have different dimensions {sorted(dims)}")
        self.parts = parts

    @property
    def dim(self) -> int:  # type: ignore[override]
        return self.parts[0].dim

    def _signs(self) -> list[float]:
        return [1.0] * len(self.parts)

    def _query(self, x: np.ndarray) -> Query:
        queries = [p._query(x) for p in self.parts]
        signs = self._signs()
        phi = np.stack([s * q.distance for s, q in zip(signs, queries, strict=True)])
        k = (phi if self.pick > 0 else -phi).argmin(axis=0)
        rows = np.arange(x.shape[0])
        closest = np.stack([q.closest for q in queries])[k, rows]
        normal = np.stack([s * q.normal for s, q in zip(signs, queries, strict=True)])[k, rows]
        return Query(phi[k, rows], closest, normal)

    def to_dict(self) -> dict[str, Any]:
        return {"shape": self.kind, "parts": [p.to_dict() for p in self.parts]}

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Shape:
        _keys(cls, params, "parts")
        return cls([shape_from_dict(p) for p in params["parts"]])

    def __repr__(self) -> str:
        return f"{type(self).__name__}({list(self.parts)!r})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.parts == self.parts  # type: ignore[attr-defined]

    __hash__ = None  # type: ignore[assignment]


class Union(_Combination):
    """Points in any of the parts."""

    kind: ClassVar[str] = "union"
    pick: ClassVar[int] = 1

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = [p.bounds() for p in self.parts]
        return np.min([lo for lo, _ in b], axis=0), np.max([hi for _, hi in b], axis=0)


class Intersection(_Combination):
    """Points in every part."""

    kind: ClassVar[str] = "intersection"
    pick: ClassVar[int] = -1

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        b = [p.bounds() for p in self.parts]
        return np.max([lo for lo, _ in b], axis=0), np.min([hi for _, hi in b], axis=0)


class Difference(Intersection):
    """Points in `base` and not in `cut`: base intersected with the complement of cut."""

    kind: ClassVar[str] = "difference"

    def __init__(self, base: Shape, cut: Shape) -> None:
        super().__init__((base, cut))

    def _signs(self) -> list[float]:
        return [1.0, -1.0]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.parts[0].bounds()

    def to_dict(self) -> dict[str, Any]:
        return {"shape": self.kind, "base": self.parts[0].to_dict(),
                "cut": self.parts[1].to_dict()}  # fmt: skip

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> Difference:
        _keys(cls, params, "base", "cut")
        return cls(shape_from_dict(params["base"]), shape_from_dict(params["cut"]))


for _cls in (Box, Sphere, HalfPlane, Cylinder, Polygon, TriangleMesh, Union, Intersection,
             Difference, Transformed):  # fmt: skip
    SHAPES.add(_cls.kind, _cls)
