"""Solids of any shape: wall particles from a shape's signed distance.

A :class:`Solid` is a shape (:mod:`isph.shapes`) the fluid may not enter.  Its wall
particles are the domain lattice's points inside it to ``scene.wall_layers``
spacings below its surface (the kernel's support: what a fluid particle beside the
surface can reach), each with the solid's index in ``ParticleSet.wall`` (after the
box sides, :data:`SOLID_BASE` + k) and the outward normal of the fluid there (into
the solid, -n of the shape).  The wall model of the projection then works as it
does for the box's faces, from the shape instead of a side
(:mod:`isph.flow.walls`): a wall particle's mirror image is its point reflection
through its closest surface point, x_m = 2 x_s - x_b (a box face's mirror, and a
box corner's point reflection, are this); a fluid particle is held ``min_gap`` off
the surface along the normal; a fluid particle inside a solid is an error that
names the solid.  Fluid lattice points closer than :data:`FLUID_GAP` to a solid
are removed when the particles are built (a warning gives how many).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import SIDES
from ..shapes import Shape, shape_from_dict

__all__ = ["FLUID_GAP", "SLIPS", "SOLID_BASE", "Solid", "solid_layers", "trim_fluid"]

#: ``ParticleSet.wall`` of solid k's particles is SOLID_BASE + k (the box sides first)
SOLID_BASE = len(SIDES)
#: the wall conditions a solid can have
SLIPS = ("no_slip", "free_slip")
#: fluid lattice points nearer than this (in dx) to a solid's surface are not built
#: (the step's clamp holds a particle dx / 4 off it)
FLUID_GAP = 0.25


@dataclass(frozen=True)
class Solid:
    """A solid body of the scene: its shape and its wall condition.

    Parameters
    ----------
    shape : Shape
        Where the solid is (phi < 0 inside).
    slip : str
        ``"no_slip"`` (the fluid's velocity continued through the surface to the
        solid's) or ``"free_slip"`` (no shear stress: the fluid's velocity at the
        mirror point reflected in the surface, :func:`isph.flow.walls.slip_reflections`).
    name : str
        Named in errors and records ("solid k" if empty).
    """

    shape: Shape
    slip: str = "no_slip"
    name: str = ""

    def label(self, k: int) -> str:
        return self.name or f"solid {k}"

    def check(self, k: int, dim: int) -> None:
        where = f"scene.solids[{k}]"
        if not isinstance(self.shape, Shape) or self.shape.dim != dim:
            raise InputError(f"{where}.shape must be a {dim}D shape; got {self.shape!r}")
        if self.slip not in SLIPS:
            raise InputError(f"{where}.slip must be one of {', '.join(SLIPS)}; got {self.slip!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"shape": self.shape.to_dict(), "slip": self.slip, "name": self.name}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], k: int = 0) -> Solid:
        where = f"scene.solids[{k}]"
        if not isinstance(data, Mapping) or "shape" not in data:
            raise InputError(f"{where} must be a mapping with a 'shape'; got {data!r}")
        unknown = sorted(set(data) - {"shape", "slip", "name"})
        if unknown:
            raise InputError(f"{where}: unknown key {unknown[0]!r}; valid keys are: "
                             "shape, slip, name")  # fmt: skip
        try:
            shape = shape_from_dict(data["shape"])
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        return cls(shape, data.get("slip", "no_slip"), data.get("name", ""))


def solid_layers(
    solids: Sequence[Solid], dx: float, layers: int, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wall particles of every solid: (points (m, d), wall index (m,), normals (m, d)).

    The domain lattice's points with -layers dx <= phi < 0, in the domain box; a point
    inside two solids belongs to the first.
    """
    d = lo.size
    points, owner, normals = [np.zeros((0, d))], [np.zeros(0, dtype=np.int64)], [np.zeros((0, d))]
    taken = np.zeros((0, d))
    for k, solid in enumerate(solids):
        x = solid.shape.fill(dx, lo, (lo, hi))
        if not x.size:
            raise InputError(f"scene.solids[{k}] ({solid.label(k)}) holds no lattice point")
        q = solid.shape.query(x)
        keep = q.distance >= -layers * dx
        x, normal = x[keep], -q.normal[keep]
        if taken.shape[0]:
            fresh = ~_among(x, taken, dx)
            x, normal = x[fresh], normal[fresh]
        points.append(x)
        owner.append(np.full(x.shape[0], SOLID_BASE + k, dtype=np.int64))
        normals.append(normal)
        taken = np.concatenate([taken, x])
    return np.concatenate(points), np.concatenate(owner), np.concatenate(normals)


def trim_fluid(fluid: np.ndarray, solids: Sequence[Solid], dx: float) -> tuple[np.ndarray, dict]:
    """The fluid points at least FLUID_GAP dx outside every solid, and how many each
    solid removed ({label: count}, only solids that removed some)."""
    removed: dict[str, int] = {}
    keep = np.ones(fluid.shape[0], dtype=bool)
    for k, solid in enumerate(solids):
        near = solid.shape.signed_distance(fluid) < FLUID_GAP * dx
        if (near & keep).any():
            removed[solid.label(k)] = int((near & keep).sum())
        keep &= ~near
    return fluid[keep], removed


def _among(x: np.ndarray, others: np.ndarray, dx: float) -> np.ndarray:
    """Which points of x coincide (to 1e-6 dx) with one of `others`."""
    scale = 1e-6 * dx
    key = {tuple(r) for r in np.rint(others / scale).astype(np.int64).tolist()}
    return np.array([tuple(r) in key for r in np.rint(x / scale).astype(np.int64).tolist()],
                    dtype=bool)  # fmt: skip
