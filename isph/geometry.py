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
