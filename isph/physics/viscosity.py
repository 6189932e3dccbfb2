"""Laminar viscosity with no-slip walls."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..operators import apply_weights
from ..poisson.laplacian import ETA2
from .base import Param, Term, register


class Viscosity(Term):
    """Laminar viscous acceleration nu Lap u, for constant nu.

    ``operator = "consistent"`` (default): the Laplacian of each velocity
    component from the kernel-weighted least-squares quadratic fit
    (:func:`isph.operators.least_squares_weights`; exact for quadratic fields).
    ``"morris"``: Morris, Fox & Zhu (1997), J. Comput. Phys. 136:214, eq. (30),

        (nu Lap u)_i = sum_j 2 nu V_j F_ij r_ij^2 / (r_ij^2 + 0.01 h^2) (u_i - u_j),

    F_ij = (1/(h r)) dW/dR, which is a few per cent off even on a lattice (the
    viscous force of a steady Poiseuille flow 3 % short at h = 1.3 dx).  Both sum
    over fluid and wall neighbours; no-slip walls: a wall particle carries its
    ghost velocity (:func:`isph.walls.ghost_velocities`), the fluid's profile
    continued through the face with the wall's velocity on it.  Time-step
    limit: dt <= C_v h^2 / nu.
    """

    NAME = "viscosity"
    PARAMS = {
        "nu": Param(
            None, lambda v, s: float(v) > 0 and math.isfinite(float(v)), "kinematic viscosity > 0"
        ),
        "operator": Param(
            "consistent", lambda v, s: v in ("consistent", "morris"), "'consistent' or 'morris'"
        ),
    }
    HOOKS = ("acceleration", "dt_limit")

    def acceleration(self, ctx) -> np.ndarray:
        nl, ps = ctx.nl, ctx.particles
        u = ctx.mirrored(ctx.u)
        nu = float(self.params["nu"])
        if self.params["operator"] == "consistent":
            w, _ = ctx.least_squares()
            out = nu * apply_weights(nl, w[:, -1], u)
            out[~ctx.fluid] = 0.0
            return out
        out = np.zeros_like(u)
        h2 = ETA2 * self.scene.h**2
        _morris(nl.indptr, nl.indices, nl.r, ctx.kernel_gradient(), ps.volume, ctx.fluid, u,
                2.0 * nu, h2, out)  # fmt: skip
        return out

    def dt_limit(self, scene, ps) -> float:
        return scene.time.viscous * scene.h**2 / float(self.params["nu"])


@njit(cache=True)
def _morris(indptr, indices, r, kgf, vol, fluid, u, two_nu, h2, out):
    d = u.shape[1]
    for i in range(indptr.shape[0] - 1):
        if not fluid[i]:
            continue
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                continue
            c = two_nu * vol[j] * kgf[p] * r[p] * r[p] / (r[p] * r[p] + h2)
            for a in range(d):
                out[i, a] += c * (u[i, a] - u[j, a])


register(Viscosity)
