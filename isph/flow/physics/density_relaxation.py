"""Density relaxation: a source in the pressure equation that evens out the particle
concentration."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from ...kernels import lattice_concentration
from ...operators import shepard_sum
from .base import Param, Physics, Term, register
from .memory import ParticleMemory

if TYPE_CHECKING:
    from ..projection.context import StepContext

__all__ = ["SOURCE_ON", "DensityRelaxation"]

#: what a divergence source moves: the particles alone, or the fluid's velocity
SOURCE_ON = ("positions", "velocity")


class DensityRelaxation(Term):
    """Relax the particle concentration towards that of evenly spread particles.

    The projection makes the velocity discretely divergence-free, but the
    particles it moves still crowd and thin out (the discrete divergence is not
    the rate of change of the concentration), and shifting evens them out only
    as fast as its stability limit allows.  This term asks for the divergence
    that undoes the concentration error C_i / C_0 - 1 over a relaxation time T,

        V_i div w_i = V_i (C_i / C_0 - 1) / max(T, dt),   T = tau h / U,

    C_i = sum_j V_j W_ij (:func:`isph.operators.shepard_sum`), C_0 the lattice's
    (:func:`isph.kernels.lattice_concentration`), U = max |u| over the fluid and the walls:
    the mixed source of the pressure equation (divergence-free plus
    density-invariant) of Asai et al. (2012), J. Appl. Mech. 15:263, and Khayyer &
    Gotoh (2011), J. Comput. Phys. 230:3093, with the relaxation expressed in
    time rather than per step, so that the steady state does not move with dt.

    ``on = "positions"`` (default): w is a transport velocity that moves the
    particles only, dx = dt w = V^-1 C^T psi with K psi = dt V div w (a second
    solve with the pressure solve's matrix and preconditioner, to ``rtol``), added
    to the shift and carried like it; the fluid's velocity keeps no trace of it.
    The move needs no tight solve: each step's source is measured afresh from the
    concentration, so a residual is corrected by the next steps as any other
    concentration error (rtol 1e-2 takes 3.5 warm-started iterations a step in
    the cavity at nx 50 against 10 at the pressure solve's tolerance).
    ``on = "velocity"``: w is the fluid velocity, the source added to the
    pressure equation's right-hand side (one solve, as Asai et al.); the
    compressive velocity stays in the momentum and feeds kinetic energy into a
    nearly inviscid flow (``docs/projection.md``).  Either way the source only
    adds a right-hand side: the step's operators and their non-expansive bound
    are unchanged.  In a closed domain the source's mean is removed (the
    pressure equation is solvable only for a zero-mean divergence); particles
    whose support meets a free surface get none (their concentration is low
    because the support is cut, not because they thinned out).
    """

    NAME = "density_relaxation"
    PARAMS = {
        "tau": Param(10.0, lambda v, s: 0 < float(v) < np.inf,
                     "relaxation time", "h / max|u|"),
        "on": Param("positions", lambda v, s: v in SOURCE_ON,
                    "'positions' (a transport velocity) or 'velocity' (the fluid's)"),
        "rtol": Param(1e-2, lambda v, s: 0 < float(v) < 1,
                      "relative residual of the positions form's solve (at least the "
                      "pressure solve's)"),
    }  # fmt: skip

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        self.c0 = lattice_concentration(scene.kernel, scene.dim, scene.h_factor)
        self.source_on = self.params["on"]
        self.source_rtol = float(self.params["rtol"])
        if self.source_on == "positions":
            self.potential = ParticleMemory()  # its move's psi, the next solve's start

    def bind(self, physics: Physics) -> None:
        if physics.fixed_frame:
            names = ", ".join(repr(n) for n in physics.names_providing("fixed_frame"))
            raise InputError(
                "effect 'density_relaxation' needs moving particles; the scene names "
                f"{names} (fixed particles, whose concentration cannot change)"
            )

    def divergence_source(self, ctx: StepContext) -> np.ndarray:
        """The target V_i div w_i of every particle (zero off the fluid)."""
        ps = ctx.particles
        speed = ps.max_speed()
        rate = min(speed / (float(self.params["tau"]) * self.scene.h), 1.0 / ctx.dt)
        c = shepard_sum(ctx.nl, ps.volume, self.scene.kernel)
        out = np.where(ctx.fluid, rate * ps.volume * (c / self.c0 - 1.0), 0.0)
        if ctx.surface_mask is not None:
            out[ctx.near_surface()] = 0.0
        return out


register(DensityRelaxation)
