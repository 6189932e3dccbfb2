"""Eulerian frame: the particles stay where they are."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .base import Physics, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext
    from ..scene import Scene


class Eulerian(Term):
    """Fixed particles with the convective acceleration -(u . grad) u.

    Eulerian ISPH (Lind & Stansby 2016, J. Comput. Phys. 326:290): the
    particles are a fixed meshless grid, the material derivative gets its
    convective part from the pair weights' gradient,

        Du/Dt = du/dt + (u . grad) u,

    and no particle ever moves (no advection, no shifting needed).  The
    explicit update is stable for dt <= 2 nu / |u|^2 (advection-diffusion)
    besides the CFL limit.
    """

    NAME = "eulerian"
    PARAMS = {}

    def acceleration(self, ctx: StepContext) -> np.ndarray:
        out = -np.einsum("ia,iab->ib", ctx.u, ctx.velocity_gradient())
        out[~ctx.fluid] = 0.0
        return out

    def fixed_frame(self) -> bool:
        return True

    def bind(self, physics: Physics) -> None:
        self._nu = physics.viscosity  # the advection's stability needs the diffusion

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        """Forward Euler on central advection-diffusion: dt <= nu / |u|^2 (half of 2 nu/|u|^2)."""
        nu = self._nu
        speed2 = float((ps.v**2).sum(axis=1).max())
        return nu / speed2 if nu > 0 and speed2 > 0 else math.inf


register(Eulerian)
