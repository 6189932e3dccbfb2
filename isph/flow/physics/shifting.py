"""Particle shifting: keeps a Lagrangian particle distribution regular."""

from __future__ import annotations

import functools
import itertools
from typing import TYPE_CHECKING

import numpy as np

from ...kernels import get_kernel, lattice_offsets
from ...operators import apply_weights
from .base import Param, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext
    from ..scene import Scene

__all__ = ["AMBIGUOUS", "LIMITS", "Shifting", "band_normals", "monotone_limit"]

#: the cap of D in units of :func:`monotone_limit` (0: none): "stable" is where the
#: particle-scale modes start to grow; "dt" caps there too and limits the step so
#: that A h U dt stays below the cap (the shifting per unit time stays A h U)
LIMITS = {"monotone": 1.0, "stable": 2.0, "dt": 2.0, "none": 0.0}

#: below this length the mean of a particle's surface neighbours' normals has no
#: direction (opposite surfaces in one support)
AMBIGUOUS = 0.5


@functools.lru_cache(maxsize=32)
def monotone_limit(kernel: str, dim: int, h_over_dx: float) -> float:
    """The largest Fickian shifting coefficient D / h^2 that cannot overshoot.

    Linearised on a lattice of spacing dx, a displacement mode a e^{i k.x} is
    shifted by -D S(k) a, S(k) = sum_j V_j H(x_j) (1 - cos k.x_j) with H the
    Hessian of W: the shift maps a to (I - D S(k)) a.  For D lambda_max <= 1 no
    mode changes sign (the shift relaxes the disorder, it does not flip it); for
    D lambda_max > 2 the particle-scale modes grow and only the ``max_shift`` cap
    bounds them, the particles jumping back and forth every step.  Returns
    1 / (h^2 max_k lambda_max(S(k))), the max over a grid of k in [0, pi/dx]^dim
    (0.39 for the quartic kernel at h = 1.3 dx, 2D and 3D).
    """
    k = get_kernel(kernel)
    h = float(h_over_dx)  # dx = 1
    pts = lattice_offsets(k, dim, h)
    r = np.linalg.norm(pts, axis=1)
    e = 1e-6 * h
    w1 = (k.W(r + e, h, dim) - k.W(r - e, h, dim)) / (2 * e)
    w2 = (k.W(r + e, h, dim) - 2 * k.W(r, h, dim) + k.W(r - e, h, dim)) / (e * e)
    u = pts / r[:, None]
    uu = u[:, :, None] * u[:, None, :]
    hessian = w2[:, None, None] * uu + (w1 / r)[:, None, None] * (np.eye(dim) - uu)
    grid = np.array(list(itertools.product(np.linspace(0.0, np.pi, 33 if dim < 3 else 17),
                                           repeat=dim)))  # fmt: skip
    weight = 1.0 - np.cos(grid @ pts.T)  # (modes, neighbours)
    S = np.einsum("mj,jab->mab", weight, hessian)
    return float(1.0 / (h * h * np.linalg.eigvalsh(S).max()))


class Shifting(Term):
    """Shift fluid particles towards a uniform distribution.

    ``lind`` (default) - Fickian shifting of Lind et al. (2012), J. Comput.
    Phys. 231:1499:

        dr_i = -D_i grad C_i,   D_i = A h U dt,   grad C_i = sum_j V_j grad W_ij,

    with U = max_j |u_j| (``speed = "max"``, default) or U = |u_i| (``"local"``,
    Lind's original).  The local speed vanishes where shifting is needed most:
    next to no-slip walls (particles then drift into the wall) and at
    stagnation points.  D = A h U dt grows with dt, and beyond
    :func:`monotone_limit` h^2 the shift overshoots, beyond twice that it grows
    (Taylor-Green at A = 6, cfl 0.25: D = 1.5 h^2, consecutive shifts
    anticorrelated at -0.96 and 0.2 dx each, the particles jumping back and forth
    every step).  ``limit = "stable"`` (default) caps D at twice the limit,
    ``"monotone"`` at the limit, ``"none"`` leaves D as it is.  A cap
    makes the shifting per unit time, D / dt, fall as dt grows (a steady state
    that hangs on the shifting then hangs on dt); ``"dt"`` instead limits the
    step to dt <= 2 / lambda_max h / (A U_max), so D never reaches the cap.

    ``xu`` - Xu, Stansby & Laurence (2009), J. Comput. Phys. 228:6703:

        dr_i = C alpha r_i^2 sum_j r_ij / |r_ij|^3,   alpha = max|u| dt,

    with r_i the mean neighbour distance.  Near a free surface only the
    tangential part (I - n n) dr is kept (Lind et al. 2012).  Each shift is
    capped at ``max_shift`` dx, and the fields are carried with it to first
    order: phi(x + dr) = phi + dr . grad phi.

    Near a free surface means every particle with a surface particle in its
    support, each kept tangential to the surface around it (:func:`band_normals`):
    their supports are cut too, and grad C pushes them outwards.  With only the
    surface particles kept tangential the band beneath them swelled out: the 2D dam
    break's fluid thinned to C = 0.971 C_0 by T = 2.3 and gained 3.3 % of its
    mechanical energy (``docs/simulator.md``).
    """

    NAME = "shifting"
    PARAMS = {
        "kind": Param("lind", lambda v, s: v in ("lind", "xu"), "'lind' or 'xu'"),
        "A": Param(2.0, lambda v, s: 0 < float(v) <= 10, "Lind coefficient A (1..6 typical)"),
        "C": Param(0.04, lambda v, s: 0 < float(v) <= 1, "Xu coefficient C"),
        "max_shift": Param(0.1, lambda v, s: 0 < float(v) <= 0.5, "largest shift", "dx"),
        "speed": Param("max", lambda v, s: v in ("max", "local"), "'max' or 'local' speed in D"),
        "limit": Param(
            "stable",
            lambda v, s: v in LIMITS,
            "'monotone' (D capped where the shift would overshoot), 'stable' "
            "(where it would grow), 'dt' (dt limited to keep D below that) "
            "or 'none'",
        ),
    }

    def _cap(self) -> float:
        """The largest D (0: no cap)."""
        factor = LIMITS[self.params["limit"]]
        scene = self.scene
        return factor * monotone_limit(scene.kernel, scene.dim, scene.h_factor) * scene.h**2

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        """dt <= cap / (A h U_max) with ``limit = "dt"`` (Lind's law), else no limit."""
        if self.params["limit"] != "dt" or self.params["kind"] != "lind" or not ps.fluid.any():
            return np.inf
        speed = ps.max_speed(ps.fluid)
        if speed == 0.0:
            return np.inf
        return self._cap() / (float(self.params["A"]) * scene.h * speed)

    def shift(self, ctx: StepContext) -> np.ndarray:
        """Shift vectors of every particle (zero except on fluid particles)."""
        ps = ctx.particles
        h, dt = self.scene.h, ctx.dt
        if self.params["kind"] == "lind":
            grad_c, _ = ctx.kernel_sums()
            speed = np.linalg.norm(ps.v, axis=1)
            if self.params["speed"] == "max":
                speed = np.full_like(speed, speed[ps.fluid].max() if ps.fluid.any() else 0.0)
            D = float(self.params["A"]) * h * speed * dt
            if LIMITS[self.params["limit"]]:
                D = np.minimum(D, self._cap())
            dr = -D[:, None] * grad_c
        else:
            dr = self._xu(ctx)
        dr[~ps.fluid] = 0.0
        if ctx.surface_mask is not None:
            near = ctx.near_surface()
            n = band_normals(ctx, near)
            tangent = dr[near] - np.einsum("ia,ia->i", dr[near], n)[:, None] * n
            dr[near] = np.where(n.any(axis=1)[:, None], tangent, 0.0)  # no tangent: stay
        cap = float(self.params["max_shift"]) * self.scene.dx
        size = np.linalg.norm(dr, axis=1)
        big = size > cap
        dr[big] *= (cap / size[big])[:, None]
        return dr

    def _xu(self, ctx: StepContext) -> np.ndarray:
        nl = ctx.nl
        r = nl.r
        inv3 = np.divide(1.0, r**3, out=np.zeros_like(r), where=r > 0)  # the self pair: 0
        push = apply_weights(nl, nl.dx * inv3[:, None], np.ones(nl.n))  # sum_j r_ij / r^3
        counts = np.maximum(nl.counts(), 1)
        mean_r = apply_weights(nl, r, np.ones(nl.n)) / counts
        alpha = float(np.linalg.norm(ctx.particles.v, axis=1).max()) * ctx.dt
        return float(self.params["C"]) * alpha * mean_r[:, None] ** 2 * push


def band_normals(ctx, near: np.ndarray) -> np.ndarray:
    """Unit normals (m, d) of the particles `near` the free surface: a surface
    particle's own, any other's the mean of its surface neighbours' normals; zero
    where that mean is shorter than ``AMBIGUOUS`` (a thin sheet or jet, surfaces on
    several sides: no tangent, so no shift)."""
    surface, normals = ctx.surface_mask, ctx.surface_normals
    nl = ctx.nl
    total = apply_weights(nl, np.ones(nl.nnz), normals * surface[:, None])[near]
    mean = total / np.maximum(ctx.surface_neighbours()[near], 1.0)[:, None]
    length = np.linalg.norm(mean, axis=1)
    out = np.where((length >= AMBIGUOUS)[:, None], mean / np.maximum(length, 1e-300)[:, None], 0.0)
    own = surface[near]
    out[own] = normals[near][own]
    return out


register(Shifting)
