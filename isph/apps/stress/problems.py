"""Particle sets of the hard cases: disordered clouds with near-coincident pairs
and sparse outliers, graded spacing, thin strips, layered densities.

Every factory returns plain arrays (points, masks, h, volume) for
:func:`isph.poisson.solve_poisson`, with the manufactured solution of
:func:`isph.poisson.gallery.manufactured` where one is used.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...geometry import lattice
from ...poisson.gallery import manufactured

__all__ = ["Cloud", "disordered_box", "graded_box", "layered_box", "thin_strip"]

#: near-coincident pairs sit this far apart, in units of h
PAIR_DISTANCE = 1e-6


@dataclass
class Cloud:
    """Points with Dirichlet data u = the manufactured solution on `dirichlet`."""

    points: np.ndarray
    dirichlet: np.ndarray
    h: np.ndarray | float
    volume: np.ndarray | float
    marked: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def exact(self) -> np.ndarray:
        return manufactured(self.points)[0]

    def arguments(self) -> dict:
        u, _, f = manufactured(self.points)
        return dict(points=self.points, f=f, volume=self.volume, h=self.h,
                    dirichlet=(self.dirichlet, u))  # fmt: skip


def _unit_box_surface(m: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(interior lattice, surface particles) of the vertex lattice of [0, 1]^dim."""
    axes = [np.linspace(0.0, 1.0, m + 1)] * dim
    grid = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    surface = ((grid <= 1e-12) | (grid >= 1 - 1e-12)).any(axis=1)
    return grid[~surface], grid[surface]


def disordered_box(
    m: int, disorder: float | str, *, dim: int = 2, pairs: float = 0.02, outliers: int = 3,
    h_factor: float = 1.3, seed: int = 0,
) -> Cloud:  # fmt: skip
    """Interior particles of [0, 1]^dim from a lattice (disorder 0) through a jitter of
    `disorder` dx to uniform random points ("random", no minimum spacing); a share
    `pairs` of them moved to PAIR_DISTANCE h from another one; `outliers` particles
    outside the box with fewer than d + 1 neighbours (marked); Dirichlet surface."""
    rng = np.random.default_rng(seed)
    dx = 1.0 / m
    h = h_factor * dx
    inner, surface = _unit_box_surface(m, dim)
    if disorder == "random":
        inner = rng.random(inner.shape)
    else:
        inner = (inner + (rng.random(inner.shape) - 0.5) * float(disorder) * dx).clip(0.0, 1.0)
    k = int(pairs * inner.shape[0])
    if k:
        idx = rng.choice(inner.shape[0], 2 * k, replace=False)
        step = rng.normal(size=(k, dim))
        step *= PAIR_DISTANCE * h / np.linalg.norm(step, axis=1)[:, None]
        inner[idx[k:]] = inner[idx[:k]] + step
    # outliers beyond the face x0 = 0, one support radius minus a little from it: they
    # see one or two surface particles only
    out = np.full((outliers, dim), 0.5)
    out[:, 0] = -1.9 * h
    out[:, 1] = 0.2 + 0.6 * np.arange(outliers) / max(outliers, 1)
    pts = np.concatenate([inner, surface, out])
    n_in, n_s = inner.shape[0], surface.shape[0]
    dmask = np.zeros(pts.shape[0], dtype=bool)
    dmask[n_in : n_in + n_s] = True
    return Cloud(pts, dmask, h, dx**dim, np.arange(n_in + n_s, pts.shape[0]))


def graded_box(m: int, ratio: float = 4.0, *, jitter: float = 0.3, seed: int = 0) -> Cloud:
    """[0, 1]^2 with spacing growing geometrically by `ratio` along each axis
    (x = (r^s - 1) / (r - 1), s uniform), h = 1.3 x the local spacing, jittered."""
    s = np.linspace(0.0, 1.0, m + 1)
    x = (ratio**s - 1.0) / (ratio - 1.0)
    gap = np.gradient(x)
    X, Y = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
    ix, iy = X.ravel(), Y.ravel()
    pts = np.stack([x[ix], x[iy]], axis=1)
    spacing = np.maximum(gap[ix], gap[iy])
    dmask = (ix == 0) | (iy == 0) | (ix == m) | (iy == m)
    rng = np.random.default_rng(seed)
    inner = ~dmask
    pts[inner] += (rng.random((int(inner.sum()), 2)) - 0.5) * jitter * spacing[inner, None]
    return Cloud(pts, dmask, 1.3 * spacing, gap[ix] * gap[iy])


def thin_strip(m: int, aspect: float = 50.0, *, jitter: float = 0.5, seed: int = 0) -> Cloud:
    """[0, 1] x [0, 1/aspect] with spacing 1/m, one Dirichlet layer on its edges."""
    dx = 1.0 / m
    width = 1.0 / aspect
    rng = np.random.default_rng(seed)
    inner = lattice([0.0, 0.0], [1.0, width], dx)
    inner = inner + (rng.random(inner.shape) - 0.5) * jitter * dx
    xs = np.linspace(0.0, 1.0, m + 1)
    ys = np.linspace(0.0, width, round(width / dx) + 1)[1:-1]
    edge = np.concatenate([
        np.stack([xs, np.zeros_like(xs)], 1), np.stack([xs, np.full_like(xs, width)], 1),
        np.stack([np.zeros_like(ys), ys], 1), np.stack([np.ones_like(ys), ys], 1),
    ])  # fmt: skip
    pts = np.concatenate([inner, edge])
    return Cloud(pts, np.arange(pts.shape[0]) >= inner.shape[0], 1.3 * dx, dx * dx)


def layered_box(m: int, ratio: float, *, seed: int = 0) -> tuple[Cloud, np.ndarray, np.ndarray]:
    """A jittered unit square, density `ratio` below y = 1/2 and 1 above.

    Returns (cloud, density, exact) for div((1/rho) grad p) = 0 with p = 0 at
    y = 0 and p = 1 at y = 1 (Dirichlet on all faces, p = exact there): p is
    piecewise linear in y with a continuous flux (1/rho) dp/dy, so
    p = y rho_lo / q below 1/2 and 1 - (1 - y) / q above, q = (rho_lo + 1) / 2.
    """
    cloud = disordered_box(m, 0.5, pairs=0.0, outliers=0, seed=seed)
    y = cloud.points[:, 1]
    rho = np.where(y < 0.5, ratio, 1.0)
    q = (ratio + 1.0) / 2.0
    exact = np.where(y < 0.5, y * ratio / q, 1.0 - (1.0 - y) / q)
    return cloud, rho, exact
