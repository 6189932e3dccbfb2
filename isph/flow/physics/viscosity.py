"""Laminar viscosity with no-slip walls."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange

from ...config import threads_for
from ...operators import apply_weights, least_squares_weights
from ...poisson.laplacian import ETA2
from .base import Param, Physics, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext
    from ..scene import Scene


def _consistent(ctx, u: np.ndarray, nu: float) -> np.ndarray:
    w, _ = ctx.least_squares()
    out = nu * apply_weights(ctx.nl, w[:, -1], u)
    out[~ctx.fluid] = 0.0
    return out


def _morris(ctx, u: np.ndarray, nu: float) -> np.ndarray:
    nl = ctx.nl
    out = np.zeros_like(u)
    h2 = ETA2 * ctx.scene.h**2
    threads_for(nl.nnz)
    _morris_sum(nl.indptr, nl.indices, nl.r, ctx.kernel_gradient(), ctx.particles.volume,
                ctx.fluid, u, 2.0 * nu, h2, out)  # fmt: skip
    return out


OPERATORS = {  # viscosity.operator: name -> (ctx, u, nu) -> nu Lap u on the fluid
    "consistent": _consistent,
    "morris": _morris,
}


class Viscosity(Term):
    """Laminar viscous acceleration nu Lap u, for constant nu.

    ``operator = "consistent"``: the Laplacian of each velocity component from the
    kernel-weighted least-squares quadratic fit
    (:func:`isph.operators.least_squares_weights`; exact for quadratic fields).
    ``"morris"``: Morris, Fox & Zhu (1997), J. Comput. Phys. 136:214, eq. (30),

        (nu Lap u)_i = sum_j 2 nu V_j F_ij r_ij^2 / (r_ij^2 + 0.01 h^2) (u_i - u_j),

    F_ij = (1/(h r)) dW/dR.  On a lattice it misses by the lattice's second moment
    of the kernel (the viscous force of a steady Poiseuille flow 3 % short at
    h = 1.3 dx).  On particles kept disordered by shifting that bias is gone (a
    Taylor-Green vortex decays within 0.5 % of the exact rate), and the pair sum
    damps the particle-scale velocity noise that the least-squares fit passes on
    (with the fit the Taylor-Green error stopped falling beyond nx 48).  Hence
    ``"auto"`` (default): "morris" when the scene names shifting, "consistent"
    otherwise (``docs/projection.md`` has the measurements).  Both sum over fluid
    and wall neighbours; no-slip walls: a wall particle carries its ghost velocity
    (:func:`isph.flow.walls.ghost_velocities`), the fluid's profile continued through
    the face with the wall's velocity on it.  Time-step limit: dt <= C_v h^2 / nu.
    """

    NAME = "viscosity"
    PARAMS = {
        "nu": Param(
            None,
            lambda v, s: float(v) > 0 and math.isfinite(float(v)),
            "kinematic viscosity > 0",
            "m^2/s",
        ),
        "operator": Param(
            "auto",
            lambda v, s: v in ("auto", *OPERATORS),
            "'auto' or one of " + ", ".join(map(repr, OPERATORS)),
        ),
    }
    NEEDS = {"surface_stress": "surface"}  # a stress the free surface carries

    def __init__(self, scene, **params: object) -> None:
        super().__init__(scene, **params)
        self.operator = self.params["operator"]
        self.nu = float(self.params["nu"])

    def bind(self, physics: Physics) -> None:
        if self.operator == "auto":
            self.operator = "morris" if physics.shifting else "consistent"

    def acceleration(self, ctx: StepContext) -> np.ndarray:
        u = ctx.mirrored(ctx.u)
        return OPERATORS[self.operator](ctx, u, self.nu)

    def surface_stress(self, ctx: StepContext) -> np.ndarray:
        """2 mu n . grad u . n on the free-surface particles (0 elsewhere): the viscous
        normal stress of the stress-free surface, -p + 2 mu e_nn = 0 (Lamb 1932, §348:
        what damps a wave's irrotational motion, whose nu Lap u vanishes).  grad u
        from the least-squares linear fit over each surface particle's neighbours,
        wall particles carrying their ghost velocities."""
        mask = ctx.surface_mask
        out = np.zeros(ctx.particles.n)
        if not mask.any():
            return out
        bad = np.zeros(ctx.particles.n, dtype=np.bool_)
        w = least_squares_weights(ctx.nl, ctx.particles.volume, ctx.scene.kernel, order=1,
                                  rows=mask, degenerate=bad)  # fmt: skip
        d = ctx.dim
        rows = mask & ~bad
        grad = apply_weights(ctx.nl, w, ctx.mirrored(ctx.u), rows=rows)[rows, :d]
        n = ctx.surface_normals[rows]
        e_nn = np.einsum("ia,iab,ib->i", n, grad, n)  # grad [i, a, b] = d_a u_b
        out[rows] = 2.0 * ctx.scene.rho0 * self.nu * e_nn
        return out

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        return scene.time.viscous * scene.h**2 / self.nu


@njit(cache=True, parallel=True)
def _morris_sum(indptr, indices, r, kgf, vol, fluid, u, scale, h2, out):
    d = u.shape[1]
    for i in prange(indptr.shape[0] - 1):
        if not fluid[i]:
            continue
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                continue
            c = scale * vol[j] * kgf[p] * r[p] * r[p] / (r[p] * r[p] + h2)
            for a in range(d):
                out[i, a] += c * (u[i, a] - u[j, a])


register(Viscosity)
