"""Laminar viscosity."""

from __future__ import annotations

import math

from ..operators import apply_weights
from .base import Param, Term, register


class Viscosity(Term):
    """Laminar viscous acceleration nu Lap u with the scene's Laplacian.

    With the radial (brookshaw) Laplacians this is the form of Morris, Fox &
    Zhu (1997), J. Comput. Phys. 136:214, eq. (30) for constant nu:

        (nu Lap u)_i = sum_j 2 nu V_j F_ij (u_i - u_j),

    with the consistent Laplacian the least-squares Laplacian of each velocity
    component.  Wall particles carry the wall velocity, so the sum imposes
    no-slip.  Time-step limit: dt <= C_v h^2 / nu.

    The viscous term is left out of the wall pressure condition (dp/dn =
    rho n . g): at a no-slip wall n . nu Lap u is small, except at the corners
    where a moving wall meets a fixed one, where its one-sided estimate is
    singular and kicked the corner particles out of the cavity.
    """

    AT_WALLS = False

    NAME = "viscosity"
    PARAMS = {
        "nu": Param(
            None, lambda v, s: float(v) > 0 and math.isfinite(float(v)), "kinematic viscosity > 0"
        )
    }
    HOOKS = ("acceleration", "dt_limit")

    def acceleration(self, ctx):
        return float(self.params["nu"]) * apply_weights(ctx.nl, ctx.lap, ctx.u)

    def dt_limit(self, scene, ps) -> float:
        return scene.time.viscous * scene.h**2 / float(self.params["nu"])


register(Viscosity)
