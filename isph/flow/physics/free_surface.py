"""Free surfaces: detection and the pressure condition."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...operators import apply_weights
from .base import Param, Term, register

if TYPE_CHECKING:
    from ..projection.context import StepContext

#: Lee et al. (2008) thresholds on div r (about d inside the fluid, d/2 at a surface)
DEFAULT_THRESHOLD = {2: 1.5, 3: 2.4}

#: an eigenvalue of sum_j n_j n_j^T over the walls in a support above this fraction of
#: the largest is a wall direction the surface level is made tangent to
WALL_DIRECTION = 1e-3


@dataclass
class Surface:
    """The free-surface particles of a step.

    ``normals``: outward normals -grad C / |grad C| (what shifting keeps tangential
    to); ``level_normals``: the same made tangent to the walls in their support,
    the direction of the surface level (:func:`~isph.flow.projection.pressure_space.
    surface_pressure`); ``distance``: delta, from the particle to p = 0.
    """

    mask: np.ndarray
    normals: np.ndarray
    distance: np.ndarray
    level_normals: np.ndarray


class FreeSurface(Term):
    """Free-surface particles and p = 0 on the surface.

    Detection (Lee et al. 2008, J. Comput. Phys. 227:8417): a fluid particle
    is on the surface where

        div r_i = -sum_j V_j (x_i - x_j) . grad_i W_ij < threshold

    (the sum runs over fluid and wall particles, so walls are not mistaken for
    surfaces; isolated particles are surface particles).  Its outward normal is
    n = -grad C / |grad C|.  A surface particle carries p = 0 and is not a
    pressure unknown (:mod:`isph.flow.projection.pressure_space`).  ``delta`` is the
    distance, in dx, from the particle to where p = 0 is meant to hold
    (reported with the normals).
    """

    NAME = "free_surface"
    PARAMS = {
        "threshold": Param(
            "auto",
            lambda v, s: v == "auto" or 0 < float(v) < s.dim,
            "div r below which a particle is on the surface",
        ),
        "delta": Param(
            0.5, lambda v, s: 0 <= float(v) <= 1.5, "distance of p = 0 beyond the particle", "dx"
        ),
    }

    def threshold(self) -> float:
        t = self.params["threshold"]
        return DEFAULT_THRESHOLD[self.scene.dim] if t == "auto" else float(t)

    def surface(self, ctx: StepContext) -> Surface:
        """The surface particles over the full particle set (fluid particles only)."""
        grad_c, div_r = ctx.kernel_sums()
        ps = ctx.particles
        mask = ps.fluid & (div_r < self.threshold())
        norm = np.linalg.norm(grad_c, axis=1)
        normals = np.zeros_like(grad_c)
        ok = mask & (norm > 0)
        normals[ok] = -grad_c[ok] / norm[ok, None]
        # an isolated particle has no direction: any unit vector (its row is then p = 0)
        normals[mask & ~ok, -1] = 1.0
        distance = np.where(ok, float(self.params["delta"]) * self.scene.dx, 0.0)
        level = normals.copy()
        _tangent_to_walls(ctx, level, mask)
        return Surface(mask, normals, distance, level)


def _tangent_to_walls(ctx, normals: np.ndarray, surface: np.ndarray) -> None:
    """A free surface meets a wall at right angles: drop the part of the surface
    normal along every wall direction in the support (wall particles reach above the
    fluid and tilt grad C there).  In place.  Only for the surface level: as the
    direction of tangential shifting it let a dam-break toe run into the floor.

    The wall directions are the range of N_i = sum_j n_j n_j^T over the wall
    particles j in the support (eigenvalues above ``WALL_DIRECTION`` of the largest):
    one plane wall gives one, the edge of two walls in 3D two, and the normal is
    projected onto the rest.  Removing only the summed wall normal, as for one wall,
    left the level tilted beside a 3D edge (z-component 0.9955 in a tank at rest,
    nx 5), enough to drive a steady current of 3e-4 sqrt(gH) from the first step.
    Where the walls span every direction (a curved wall, a corner) the summed normal
    is removed as before.
    """
    ps, nl = ctx.particles, ctx.nl
    d = ps.dim
    n_wall = ps.normal * ctx.wall[:, None]
    outer = apply_weights(nl, np.ones(nl.nnz), np.einsum("ia,ib->iab", n_wall, n_wall))
    beside = surface & (np.einsum("iaa->i", outer.reshape(-1, d, d)) > 0)
    if not beside.any():
        return
    lam, vec = np.linalg.eigh(outer.reshape(-1, d, d)[beside])
    wall_dir = lam > WALL_DIRECTION * lam[:, -1:]  # (m, d): which eigenvectors are walls
    n = normals[beside]
    along = np.einsum("ia,iak->ik", n, vec) * wall_dir  # components along wall directions
    projected = n - np.einsum("iak,ik->ia", vec, along)
    summed = apply_weights(nl, np.ones(nl.nnz), n_wall)[beside]
    summed /= np.linalg.norm(summed, axis=1, keepdims=True).clip(1e-300)
    single = n - np.einsum("ia,ia->i", n, summed)[:, None] * summed
    projected = np.where(wall_dir.all(axis=1)[:, None], single, projected)
    length = np.linalg.norm(projected, axis=1)
    ok = length > 1e-6
    projected[ok] /= length[ok, None]
    projected[~ok] = n[~ok]
    normals[beside] = projected


register(FreeSurface)
