"""Particle shifting: keeps a Lagrangian particle distribution regular."""

from __future__ import annotations

import numpy as np

from ..operators import apply_weights
from .base import Param, Term, register


class Shifting(Term):
    """Shift fluid particles towards a uniform distribution.

    ``lind`` (default) - Fickian shifting of Lind et al. (2012), J. Comput.
    Phys. 231:1499:

        dr_i = -D_i grad C_i,   D_i = A h U dt,   grad C_i = sum_j V_j grad W_ij,

    with U = max_j |u_j| (``speed = "max"``, default) or U = |u_i| (``"local"``,
    Lind's original).  The local speed vanishes where shifting is needed most:
    next to no-slip walls (particles then drift into the wall) and at
    stagnation points.

    ``xu`` - Xu, Stansby & Laurence (2009), J. Comput. Phys. 228:6703:

        dr_i = C alpha r_i^2 sum_j r_ij / |r_ij|^3,   alpha = max|u| dt,

    with r_i the mean neighbour distance.  Near a free surface only the
    tangential part (I - n n) dr is kept (Lind et al. 2012).  Each shift is
    capped at ``max_shift`` dx, and the fields are carried with it to first
    order: phi(x + dr) = phi + dr . grad phi.
    """

    NAME = "shifting"
    PARAMS = {
        "kind": Param("lind", lambda v, s: v in ("lind", "xu"), "'lind' or 'xu'"),
        "A": Param(2.0, lambda v, s: 0 < float(v) <= 10, "Lind coefficient A (1..6 typical)"),
        "C": Param(0.04, lambda v, s: 0 < float(v) <= 1, "Xu coefficient C"),
        "max_shift": Param(0.1, lambda v, s: 0 < float(v) <= 0.5, "largest shift, in dx"),
        "speed": Param("max", lambda v, s: v in ("max", "local"), "'max' or 'local' speed in D"),
    }
    HOOKS = ("shift",)

    def shift(self, ctx) -> np.ndarray:
        """Shift vectors of every particle (zero except on fluid particles)."""
        ps = ctx.particles
        h, dt = self.scene.h, ctx.dt
        if self.params["kind"] == "lind":
            grad_c, _ = ctx.kernel_sums()
            speed = np.linalg.norm(ps.v, axis=1)
            if self.params["speed"] == "max":
                speed = np.full_like(speed, speed[ps.fluid].max() if ps.fluid.any() else 0.0)
            dr = -float(self.params["A"]) * h * (speed * dt)[:, None] * grad_c
        else:
            dr = self._xu(ctx)
        dr[~ps.fluid] = 0.0
        if ctx.surface_mask is not None:
            near = ctx.near_surface()
            n = ctx.surface_normals[near]
            dr[near] -= np.einsum("ia,ia->i", dr[near], n)[:, None] * n
        cap = float(self.params["max_shift"]) * self.scene.dx
        size = np.linalg.norm(dr, axis=1)
        big = size > cap
        dr[big] *= (cap / size[big])[:, None]
        return dr

    def _xu(self, ctx) -> np.ndarray:
        nl = ctx.nl
        r = nl.r
        inv3 = np.where(r > 0, 1.0 / np.maximum(r, 1e-300) ** 3, 0.0)
        push = apply_weights(nl, nl.dx * inv3[:, None], np.ones(nl.n))  # sum_j r_ij / r^3
        counts = np.maximum(nl.counts(), 1)
        mean_r = apply_weights(nl, r, np.ones(nl.n)) / counts
        alpha = float(np.linalg.norm(ctx.particles.v, axis=1).max()) * ctx.dt
        return float(self.params["C"]) * alpha * mean_r[:, None] ** 2 * push


register(Shifting)
