"""Laminar viscosity with no-slip walls."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..kernels import get_kernel, kernel_value
from ..poisson.laplacian import ETA2
from .base import Param, Term, register


class Viscosity(Term):
    """Laminar viscous acceleration nu Lap u (Morris, Fox & Zhu 1997, J. Comput.
    Phys. 136:214, eq. (30), for constant nu):

        (nu Lap u)_i = sum_j 2 nu V_j F_ij r_ij^2 / (r_ij^2 + 0.01 h^2) (u_i - u_j),

    F_ij = (1/(h r)) dW/dR, over fluid and wall neighbours.  No-slip walls:
    a wall particle b carries the mirrored velocity of Adami, Hu & Adams (2012),
    J. Comput. Phys. 231:7057, eq. (23),

        u_b = 2 u_wall - sum_f W_bf u_f / sum_f W_bf,

    so that the velocity interpolated onto the wall face is the wall's, whatever
    the fluid next to it does.  Time-step limit: dt <= C_v h^2 / nu.
    """

    NAME = "viscosity"
    PARAMS = {
        "nu": Param(
            None, lambda v, s: float(v) > 0 and math.isfinite(float(v)), "kinematic viscosity > 0"
        )
    }
    HOOKS = ("acceleration", "dt_limit")

    def acceleration(self, ctx) -> np.ndarray:
        nl, ps = ctx.nl, ctx.particles
        u = mirrored_velocities(ctx)
        out = np.zeros_like(u)
        h2 = ETA2 * self.scene.h**2
        _morris(nl.indptr, nl.indices, nl.r, ctx.kernel_gradient(), ps.volume, ctx.fluid, u,
                2.0 * float(self.params["nu"]), h2, out)  # fmt: skip
        return out

    def dt_limit(self, scene, ps) -> float:
        return scene.time.viscous * scene.h**2 / float(self.params["nu"])


def mirrored_velocities(ctx) -> np.ndarray:
    """Fluid velocities at t^n and, on wall particles, Adami's mirrored velocity."""
    nl, scene = ctx.nl, ctx.scene
    bounds, w, _ = get_kernel(scene.kernel).table(ctx.dim)
    u = ctx.u.copy()
    _mirror(nl.indptr, nl.indices, nl.r, scene.h, ctx.dim, bounds, w, ctx.fluid, u)
    return u


@njit(cache=True)
def _mirror(indptr, indices, r, h, dim, bounds, w, fluid, u):
    d = u.shape[1]
    avg = np.zeros(d)
    for i in range(indptr.shape[0] - 1):
        if fluid[i]:
            continue
        wsum = 0.0
        avg[:] = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if not fluid[j]:
                continue
            wk = kernel_value(r[p] / h, bounds, w)
            wsum += wk
            for a in range(d):
                avg[a] += wk * u[j, a]
        if wsum > 0.0:
            for a in range(d):
                u[i, a] = 2.0 * u[i, a] - avg[a] / wsum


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
