"""Periodic axes of the domain box."""

from __future__ import annotations

import numpy as np

from .base import Param, Term, register

AXES = "xyz"


def _axes(value, scene) -> bool:
    names = list(value)
    return (
        bool(names) and all(a in AXES[: scene.dim] for a in names) and len(set(names)) == len(names)
    )


class Periodic(Term):
    """Periodic wrap of the named axes of the domain: the neighbour search uses
    the minimum image and particles leaving through one face re-enter through
    the opposite one.  Axes that are not named are never wrapped."""

    NAME = "periodic"
    PARAMS = {"axes": Param(None, _axes, "axis names, e.g. ['x'] or ['x', 'y']")}

    def periodic_axes(self) -> np.ndarray:
        mask = np.zeros(self.scene.dim, dtype=bool)
        for a in self.params["axes"]:
            mask[AXES.index(a)] = True
        return mask


register(Periodic)
