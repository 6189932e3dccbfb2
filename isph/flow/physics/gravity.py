"""Gravity, or any constant body force per unit mass."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .base import Param, Term, register

if TYPE_CHECKING:
    from ...particles import ParticleSet
    from ..projection.context import StepContext
    from ..scene import Scene


def _vector(value, scene) -> bool:
    v = np.asarray(value, dtype=float)
    return v.shape == (scene.dim,) and bool(np.isfinite(v).all())


class Gravity(Term):
    """Constant acceleration g (gravity, or the driving force of a channel flow).

    Adds the body force to the predictor, Du/Dt = ... + g, and to the wall
    pressures (Adami's hydrostatic shift, :mod:`isph.flow.projection.pressure_space`).

    Well balanced: the force on particle i is the pair weights' gradient of the
    potential rho g . x in difference form,

        a_i = (1/V_i) sum_j F_ij (x) (x_j - x_i) g = M1_i g,

    which is g wherever the weights reproduce linear gradients (M1 = I) and
    otherwise errs exactly as the symmetric pressure gradient of a hydrostatic
    pressure does (at a free surface, p = 0, and at the pressure unknowns, zero
    row sums, G p_hyd = rho M1 g): a fluid at rest stays at rest for any
    particle distribution, where g itself would leave the moment defect of
    truncated surface supports as a spurious current.  A particle too isolated
    to carry the moments (fewer than ``MIN_NEIGHBOURS``) falls with g.
    Time-step limit (Monaghan 1992): dt <= C_f sqrt(h / |g|).
    """

    NAME = "gravity"
    PARAMS = {"g": Param(None, _vector, "acceleration vector, one component per axis", "m/s^2")}

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        self.g = np.asarray(self.params["g"], dtype=float)

    def body_force(self) -> np.ndarray:
        return self.g

    def acceleration(self, ctx: StepContext) -> np.ndarray:
        a = np.einsum("iab,b->ia", ctx.first_moments(), self.g)
        return np.where(ctx.fluid[:, None], a, 0.0)

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        g = float(np.linalg.norm(self.g))
        return scene.time.force * math.sqrt(scene.h / g) if g > 0 else math.inf


register(Gravity, "body_force")
