"""The particles of one instant as data for the figures: positions, fields, time, and
what every picture asks of them (fluid mask, spacing, box, labels, colour ranges)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ...errors import InputError
from ...flow.run_output import particle_fields
from ...particles import FLUID, ParticleSet

__all__ = ["WALL_COLOUR", "ParticleFrame", "field_label", "load_frame", "value_range"]

#: the colour of wall particles (fluid particles take the colour map)
WALL_COLOUR = "#b8b8b8"


@dataclass(frozen=True)
class ParticleFrame:
    """The particles of one instant: positions (n, dim), their fields, the time if known."""

    points: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    time: float | None = None

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    @cached_property
    def fluid(self) -> np.ndarray:
        """Boolean mask of the fluid particles (every particle if the frame has no kind)."""
        kind = self.fields.get("kind")
        return np.ones(len(self.points), bool) if kind is None else np.asarray(kind) == FLUID

    def values(self, name: str) -> np.ndarray:
        """Field `name` per particle as floats; a vector field by its magnitude."""
        if name not in self.fields:
            raise InputError(
                f"field {name!r} is not in the frame; it has: {', '.join(self.fields)}"
            )
        a = np.asarray(self.fields[name], dtype=float)
        return np.linalg.norm(a, axis=1) if a.ndim == 2 else a

    @cached_property
    def spacing(self) -> float:
        """The particle spacing: the median of volume^(1/dim) over the fluid (every
        particle if there is none), or without a volume field the median distance to
        the nearest neighbour."""
        volume = self.fields.get("volume")
        if volume is not None:
            v = np.asarray(volume, float)
            v = v[self.fluid] if self.fluid.any() else v
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                return float(np.median(v) ** (1.0 / self.dim))
        return _nearest_spacing(self.points)

    def bounds(self, walls: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): the box of the particle centres (the fluid's only, without `walls`),
        half a spacing wider each way."""
        pad = 0.5 * self.spacing
        x = self.points if walls or not self.fluid.any() else self.points[self.fluid]
        return x.min(axis=0) - pad, x.max(axis=0) + pad


def _nearest_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance (on a sample of at most 2000 points)."""
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 1.0
    sample = points[:: max(1, len(points) // 2000)]
    d, _ = cKDTree(points).query(sample, k=2)
    return float(np.median(d[:, 1])) or 1.0


def load_frame(source: Any, time: float | None = None) -> ParticleFrame:
    """A :class:`ParticleFrame` from a ``.vtu`` path, a ParticleSet, a Simulation, a
    (points, fields) pair or a ParticleFrame.

    A frame read from a file is 2D when every z is 0: its points and vector fields
    lose the padding column.  `time` overrides the source's (a Simulation's ``t``).
    """
    if isinstance(source, ParticleFrame):
        return source if time is None else ParticleFrame(source.points, source.fields, time)
    if isinstance(source, str | os.PathLike):
        from ...io import read_frame

        points, fields = read_frame(source)
        if np.all(points[:, 2] == 0):
            points = points[:, :2]
            fields = {k: a[:, :2] if a.ndim == 2 and a.shape[1] == 3 else a
                      for k, a in fields.items()}  # fmt: skip
        return ParticleFrame(np.ascontiguousarray(points), fields, time)
    ps = getattr(source, "particles", source)
    if isinstance(ps, ParticleSet):
        t = getattr(source, "t", None) if time is None else time
        return ParticleFrame(ps.x, particle_fields(ps), None if t is None else float(t))
    if isinstance(source, tuple) and len(source) == 2:
        return ParticleFrame(np.asarray(source[0], dtype=float), dict(source[1]), time)
    raise InputError(
        "source must be a .vtu path, a ParticleSet, a Simulation or (points, fields); "
        f"got {type(source).__name__}"
    )


def field_label(name: str, frame: ParticleFrame | None = None) -> str:
    """`name` with its unit (:data:`isph.flow.run_output.FRAME_FIELDS`); a vector as |name|."""
    from ...flow.run_output import FRAME_FIELDS

    vector = frame is not None and np.ndim(frame.fields.get(name)) == 2
    label = f"|{name}|" if vector else name
    unit = FRAME_FIELDS.get(name, ("", "-"))[1]
    return label if unit == "-" else f"{label} [{unit}]"


def value_range(
    frames: Sequence[ParticleFrame], name: str, *, walls: bool = False
) -> tuple[float, float]:
    """(min, max) of a field over the fluid particles of `frames` (with `walls`, over
    every particle); a flat field is widened by 0.5 each way."""
    lo, hi = np.inf, -np.inf
    for f in frames:
        v = f.values(name) if walls else f.values(name)[f.fluid]
        v = v[np.isfinite(v)]
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    if not np.isfinite(lo):
        return 0.0, 1.0
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        return lo - 0.5, hi + 0.5
    return lo, hi
