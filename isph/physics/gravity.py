"""Gravity, or any constant body force per unit mass."""

from __future__ import annotations

import math

import numpy as np

from .base import Param, Term, register


def _vector(value, scene) -> bool:
    v = np.asarray(value, dtype=float)
    return v.shape == (scene.dim,) and bool(np.isfinite(v).all())


class Gravity(Term):
    """Constant acceleration g (gravity, or the driving force of a channel flow).

    Adds g to the predictor, Du/Dt = ... + g, and enters the wall pressure
    condition dp/dn = rho n . (g + ...).  Time-step limit (Monaghan 1992):
    dt <= C_f sqrt(h / |g|).
    """

    NAME = "gravity"
    PARAMS = {"g": Param(None, _vector, "acceleration vector, one component per axis")}
    HOOKS = ("acceleration", "dt_limit")

    def __init__(self, scene, **params) -> None:
        super().__init__(scene, **params)
        self.g = np.asarray(self.params["g"], dtype=float)

    def acceleration(self, ctx) -> np.ndarray:
        return np.broadcast_to(self.g, (ctx.n, ctx.dim))

    def dt_limit(self, scene, ps) -> float:
        g = float(np.linalg.norm(self.g))
        return scene.time.force * math.sqrt(scene.h / g) if g > 0 else math.inf


register(Gravity, "body_force")
