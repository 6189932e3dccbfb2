"""Which particles a step's pressure equation holds, and their rows.

The active set is the fluid plus the wall particles that touch it.  Rows:
Laplacian rows for bulk fluid, Neumann rows for walls, Robin rows for
free-surface particles and Dirichlet rows for particles whose neighbourhood
cannot carry the operators (isolated spray).  Wall particles touched only by
free-surface fluid (beside a waterline, under a toe) stand in air and stay out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .neighbours import NeighbourList
from .operators import apply_weights, divergence, gradient
from .particles import FLUID, WALL, ParticleSet
from .poisson.boundary import ROW_LAPLACIAN, ROW_NEUMANN, ROW_ROBIN, BoundaryConditions

__all__ = ["ActiveSet", "active_set", "defect_correction", "near"]

#: a wall particle joins the pressure equation with bulk (non-surface) fluid closer
#: than this, in dx: the fluid layer next to it, not the surface particles beside
#: it.  Measured: a wall particle level with a free surface in a Neumann row
#: coupled with the surface rows into a growing corner oscillation, and as a row
#: copying the surface pressure it made a tank at rest drift (max speed 7e-7 ->
#: 4e-3 sqrt(gH) over 10 s) and the dam break blow up at T = 0.6 instead of 1.25.
WALL_REACH = 1.05


@dataclass
class ActiveSet:
    """The particles of a step's operators and pressure equation."""

    nl: NeighbourList  # neighbour list among the active particles
    idx: np.ndarray  # their indices in the particle set
    fluid: np.ndarray  # (n_a,) bool
    wall: np.ndarray  # (n_a,) bool
    bc: BoundaryConditions  # row kinds, normals, Robin distances (values filled per step)


def near(nl: NeighbourList, mask: np.ndarray, radius: float) -> np.ndarray:
    """Particles with a particle of `mask` closer than `radius`."""
    close = np.where(nl.r < radius, 1.0, 0.0)
    return apply_weights(nl, close, mask.astype(float)) > 0


def active_set(
    ps: ParticleSet,
    full_nl: NeighbourList,
    dx: float,
    surface: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
) -> ActiveSet:
    """The active set and its row kinds; `surface` = (mask, normals, distances) or None."""
    walls = ps.kind == WALL
    reach = WALL_REACH * dx
    bulk = ps.fluid if surface is None else ps.fluid & ~surface[0]
    active = ps.fluid | (walls & near(full_nl, bulk, reach))
    if surface is not None and walls.any():
        _tangent_to_walls(full_nl, surface[1], surface[0], ps, active, dx)
    nl, idx = full_nl.subset(active)
    kind = ps.kind[idx]
    rows = np.zeros(nl.n, dtype=np.int8)
    rows[kind == WALL] = ROW_NEUMANN
    normals = ps.normal[idx].copy()
    distance = np.zeros(nl.n)
    if surface is not None:
        surf = surface[0][idx]
        rows[surf] = ROW_ROBIN
        normals[surf] = surface[1][idx][surf]
        distance[surf] = surface[2][idx][surf]
    bc = BoundaryConditions(rows, np.zeros(nl.n), normals, distance)
    return ActiveSet(nl, idx, kind == FLUID, kind == WALL, bc)


def _tangent_to_walls(nl, normals, surface, ps, active, dx) -> None:
    """A free surface meets a wall at right angles: drop the wall-normal part of
    the surface normal next to a wall (the dummies beyond the wall tilt grad C)."""
    close = np.where(nl.r < 1.5 * dx, 1.0, 0.0)
    wall_normal = apply_weights(nl, close, ps.normal * (active & (ps.kind == WALL))[:, None])
    beside = surface & (np.linalg.norm(wall_normal, axis=1) > 0)
    if not beside.any():
        return
    nw = wall_normal[beside] / np.linalg.norm(wall_normal[beside], axis=1)[:, None]
    n = normals[beside] - np.einsum("ia,ia->i", normals[beside], nw)[:, None] * nw
    size = np.linalg.norm(n, axis=1)
    ok = size > 1e-6
    n[ok] /= size[ok, None]
    n[~ok] = normals[beside][~ok]
    normals[beside] = n


def defect_correction(
    nl: NeighbourList, lap: np.ndarray, grad: np.ndarray, p_old: np.ndarray, kind: np.ndarray
) -> np.ndarray:
    """(L - D G) p^n on interior Laplacian rows: the defect of the compact Laplacian
    L against the divergence of the gradient D G that the correction applies.

    Added to the right-hand side it makes the step converge to the projection
    D G p = (rho/dt) D u* the velocity correction actually uses, so a smooth
    divergence-free field is not projected again every step (no spurious
    dissipation; Goda 1979's incremental idea as a defect correction).  Rows
    next to a wall, free-surface or isolated particle are left out: their
    one-sided stencils fed the defect of the boundary rows back (unstable).
    """
    lap_p = apply_weights(nl, lap, p_old)
    dg_p = divergence(nl, grad, gradient(nl, grad, p_old))
    boundary = (kind != ROW_LAPLACIAN).astype(float)
    interior = (kind == ROW_LAPLACIAN) & (apply_weights(nl, np.ones(nl.nnz), boundary) == 0)
    return np.where(interior, lap_p - dg_p, 0.0)
