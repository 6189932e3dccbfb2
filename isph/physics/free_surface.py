"""Free surfaces: detection and the pressure condition."""

from __future__ import annotations

import numpy as np

from .base import Param, Term, register

#: Lee et al. (2008) thresholds on div r (about d inside the fluid, d/2 at a surface)
DEFAULT_THRESHOLD = {2: 1.5, 3: 2.4}


class FreeSurface(Term):
    """Free-surface particles and p = 0 on the surface.

    Detection (Lee et al. 2008, J. Comput. Phys. 227:8417): a fluid particle
    is on the surface where

        div r_i = -sum_j V_j (x_i - x_j) . grad_i W_ij < threshold

    (the sum runs over fluid and wall particles, so walls are not mistaken for
    surfaces; isolated particles are surface particles).  Its outward normal is
    n = -grad C / |grad C|.  A surface particle carries p = 0 and is not a
    pressure unknown (:mod:`isph.projection.pressure_space`).  ``delta`` is the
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
            0.5, lambda v, s: 0 <= float(v) <= 1.5, "distance of p = 0 beyond the particle, in dx"
        ),
    }
    HOOKS = ("surface",)

    def threshold(self) -> float:
        t = self.params["threshold"]
        return DEFAULT_THRESHOLD[self.scene.dim] if t == "auto" else float(t)

    def surface(self, ctx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mask, normals, distances) over the full particle set (fluid particles only)."""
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
        return mask, normals, distance


register(FreeSurface)
