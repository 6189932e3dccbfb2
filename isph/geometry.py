"""Particle generators: lattices, jitter, random clouds, wall layers, circles.

All generators return plain arrays (points (n, d) and, where relevant, outward
unit normals), in lattice order so that neighbouring particles are close in
memory.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import InputError

__all__ = [
    "annulus",
    "box_shell",
    "circle",
    "jitter",
    "lattice",
    "random_cloud",
]


def _box(lo: Sequence[float], hi: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    lo_a = np.atleast_1d(np.asarray(lo, dtype=np.float64))
    hi_a = np.atleast_1d(np.asarray(hi, dtype=np.float64))
    if lo_a.shape != hi_a.shape or lo_a.ndim != 1 or lo_a.size not in (1, 2, 3):
        raise InputError(f"lo and hi must be sequences of 1-3 numbers; got {lo!r}, {hi!r}")
    if not (hi_a > lo_a).all():
        raise InputError(f"hi must exceed lo on every axis; got lo={lo!r}, hi={hi!r}")
    return lo_a, hi_a


def lattice(lo: Sequence[float], hi: Sequence[float], dx: float) -> np.ndarray:
    """Cell-centred lattice filling the box [lo, hi]: points lo + (k + 1/2) dx.

    The number of cells per axis is round((hi - lo) / dx), so the box should be
    a whole number of spacings.
    """
    lo_a, hi_a = _box(lo, hi)
    if not dx > 0:
        raise InputError(f"dx must be > 0; got {dx!r}")
    counts = np.maximum(np.rint((hi_a - lo_a) / dx).astype(int), 1)
    axes = [lo_a[a] + (np.arange(counts[a]) + 0.5) * dx for a in range(lo_a.size)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def jitter(points: np.ndarray, dx: float, amplitude: float, seed: int | None = 0) -> np.ndarray:
    """Displace every point uniformly by up to +-amplitude*dx/2 on each axis."""
    rng = np.random.default_rng(seed)
    return points + (rng.random(points.shape) - 0.5) * amplitude * dx


def random_cloud(
    lo: Sequence[float], hi: Sequence[float], n: int, seed: int | None = 0
) -> np.ndarray:
    """n uniformly random points in the box, sorted along a coarse cell order."""
    lo_a, hi_a = _box(lo, hi)
    rng = np.random.default_rng(seed)
    x = lo_a + rng.random((n, lo_a.size)) * (hi_a - lo_a)
    # sort by coarse cells for memory locality, like lattice order
    cells = max(1, round(n ** (1.0 / lo_a.size) / 2))
    k = np.floor((x - lo_a) / (hi_a - lo_a) * cells).clip(0, cells - 1).astype(np.int64)
    key = np.zeros(n, dtype=np.int64)
    for a in range(lo_a.size):
        key = key * cells + k[:, a]
    return x[np.argsort(key, kind="stable")]


def box_shell(lo: Sequence[float], hi: Sequence[float], dx: float, layers: int) -> np.ndarray:
    """Lattice points of `layers` spacings thickness around the box [lo, hi] (outside it).

    The points continue the cell-centred lattice of :func:`lattice`, as wall or
    ghost layers do.
    """
    lo_a, hi_a = _box(lo, hi)
    pad = layers * dx
    outer = lattice(lo_a - pad, hi_a + pad, dx)
    inside = np.all((outer > lo_a) & (outer < hi_a), axis=1)
    return outer[~inside]


def circle(
    center: Sequence[float], radius: float, dx: float, *, inward: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Points on a circle, spaced about dx, with unit normals.

    Normals point away from the centre, or towards it with ``inward=True``
    (the outward normal of a domain that lies outside the circle).
    """
    if not radius > 0:
        raise InputError(f"radius must be > 0; got {radius!r}")
    m = max(8, round(2 * np.pi * radius / dx))
    t = 2 * np.pi * (np.arange(m) + 0.5) / m
    nrm = np.stack([np.cos(t), np.sin(t)], axis=1)
    pts = np.asarray(center, dtype=np.float64) + radius * nrm
    return pts, (-nrm if inward else nrm)


def annulus(center: Sequence[float], r_in: float, r_out: float, dx: float) -> np.ndarray:
    """Lattice points strictly inside the annulus, at least dx/2 from both circles.

    ``r_in = 0`` gives a disk.
    """
    c = np.asarray(center, dtype=np.float64)
    pts = lattice(c - r_out, c + r_out, dx)
    rr = np.linalg.norm(pts - c, axis=1)
    keep = (rr < r_out - 0.5 * dx) & (rr > r_in + 0.5 * dx if r_in > 0 else True)
    return pts[keep]


SIDES = ("x-", "x+", "y-", "y+", "z-", "z+")


def side_axis(side: str) -> tuple[int, int]:
    """('y+') -> (axis 1, direction +1)."""
    return "xyz".index(side[0]), (1 if side[1] == "+" else -1)


def box_walls(
    lo: Sequence[float], hi: Sequence[float], dx: float, sides: Sequence[str], layers: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Wall-surface particles on the chosen faces of the box [lo, hi], and dummy layers.

    Surface particles sit on the faces at the lattice's cell-centre positions
    along the face, plus the edges and corners where two wall faces meet; each
    carries the outward normal of the box (the sum of the normals of the wall
    faces it lies on, normalised) and the index of its owning side (the first
    of :data:`SIDES` it lies on).  Dummy particles continue the cell-centred
    lattice `layers` spacings beyond the wall faces (not beyond open faces).

    Returns
    -------
    surface, normals, owner, dummy, dummy_owner
    """
    lo_a, hi_a = _box(lo, hi)
    d = lo_a.size
    walls = [s for s in SIDES[: 2 * d] if s in set(sides)]
    unknown = set(sides) - set(SIDES[: 2 * d])
    if unknown:
        raise InputError(f"walls: unknown sides {sorted(unknown)}; valid: {SIDES[: 2 * d]}")
    counts = np.rint((hi_a - lo_a) / dx).astype(int)
    pts = []
    for side in walls:
        a, sgn = side_axis(side)
        axes = []
        for t in range(d):
            if t == a:
                axes.append(np.array([hi_a[a] if sgn > 0 else lo_a[a]]))
                continue
            c = lo_a[t] + (np.arange(counts[t]) + 0.5) * dx
            ends = [lo_a[t]] if f"{'xyz'[t]}-" in walls else []
            ends_hi = [hi_a[t]] if f"{'xyz'[t]}+" in walls else []
            axes.append(np.concatenate([ends, c, ends_hi]))
        grid = np.meshgrid(*axes, indexing="ij")
        pts.append(np.stack([g.ravel() for g in grid], axis=1))
    if not pts:
        empty = np.zeros((0, d))
        return empty, empty, np.zeros(0, int), empty, np.zeros(0, int)
    surface = np.unique(np.concatenate(pts), axis=0)
    normals = np.zeros_like(surface)
    owner = np.full(surface.shape[0], -1)
    tol = 1e-9 * dx
    for k, side in enumerate(SIDES[: 2 * d]):
        if side not in walls:
            continue
        a, sgn = side_axis(side)
        on = np.abs(surface[:, a] - (hi_a[a] if sgn > 0 else lo_a[a])) < tol
        normals[on, a] += sgn
        owner[on & (owner < 0)] = k
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    # dummy layers: the shell beyond wall faces only
    shell = box_shell(lo_a, hi_a, dx, layers)
    keep = np.ones(shell.shape[0], dtype=bool)
    d_owner = np.full(shell.shape[0], -1)
    for k, side in enumerate(SIDES[: 2 * d]):
        a, sgn = side_axis(side)
        beyond = shell[:, a] > hi_a[a] if sgn > 0 else shell[:, a] < lo_a[a]
        if side in walls:
            d_owner[beyond & (d_owner < 0)] = k
        else:
            keep &= ~beyond
    return surface, normals, owner, shell[keep], d_owner[keep]
