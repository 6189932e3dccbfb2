"""ParticleSet: the simulation state as a structure of arrays.

Particle kinds:

``FLUID``
    Moves with the flow; carries velocity, pressure, mass.
``WALL``
    The layers of particles behind a wall face (dummy particles, Adami et al.
    2012): they carry the wall's velocity (the data of the divergence
    constraint; mirrored in the viscous term), complete the kernel support of
    the fluid next to the wall, get their pressure extrapolated from the fluid
    (:mod:`isph.flow.projection.pressure_space`) and move only if their wall does.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from .errors import InputError, particle_list

__all__ = ["FLUID", "KIND_NAMES", "WALL", "ParticleSet"]

FLUID, WALL = 0, 1
KIND_NAMES = {FLUID: "fluid", WALL: "wall"}


@dataclass
class ParticleSet:
    """All particles of a run, one array per field (row i is particle i).

    Attributes
    ----------
    x, v : ndarray (n, d)
        Position and velocity.
    p, rho, m : ndarray (n,)
        Pressure, density, mass (V = m / rho).
    kind : ndarray (n,) int8
        FLUID or WALL.
    normal : ndarray (n, d)
        Outward normal of the fluid domain at a wall particle's wall (zero on fluid).
    wall : ndarray (n,) int8
        Index of the wall (side) a WALL particle belongs to, -1 for fluid.
    """

    x: np.ndarray
    v: np.ndarray
    p: np.ndarray
    rho: np.ndarray
    m: np.ndarray
    kind: np.ndarray
    normal: np.ndarray
    wall: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @property
    def volume(self) -> np.ndarray:
        return self.m / self.rho

    @property
    def fluid(self) -> np.ndarray:
        return self.kind == FLUID

    def kinetic_energy(self) -> float:
        """Kinetic energy of the fluid particles, sum_i m_i |v_i|^2 / 2."""
        f = self.fluid
        return float(0.5 * (self.m[f] * (self.v[f] ** 2).sum(axis=1)).sum())

    def max_speed(self, mask: np.ndarray | None = None) -> float:
        """The largest |v| over the particles (those in `mask`); 0 for none."""
        v = self.v if mask is None else self.v[mask]
        return float(np.sqrt((v**2).sum(axis=1).max())) if v.shape[0] else 0.0

    def counts(self) -> dict[str, int]:
        """Particles of each kind."""
        return {name: int((self.kind == k).sum()) for k, name in KIND_NAMES.items()}

    def arrays(self) -> dict[str, np.ndarray]:
        """Every per-particle array by name (for checkpoints and output)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        out.update({f"extra.{k}": v for k, v in self.extra.items()})
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> ParticleSet:
        """Inverse of :meth:`arrays`."""
        names = [f.name for f in fields(cls) if f.name != "extra"]
        missing = [k for k in names if k not in arrays]
        if missing:
            raise InputError(f"particle arrays are missing {missing}")
        extra = {k[6:]: np.asarray(v) for k, v in arrays.items() if k.startswith("extra.")}
        return cls(**{k: np.array(arrays[k]) for k in names}, extra=extra)

    def take(self, idx: np.ndarray) -> ParticleSet:
        """A new set of the particles `idx` (copies, extras included, in that order)."""
        arrays = {k: np.array(v[idx]) for k, v in self.arrays().items()}
        return ParticleSet.from_arrays(arrays)

    def permute(self, order: np.ndarray) -> None:
        """Put the particles in `order` (a permutation of 0..n-1), every array and extra
        in place: particle ``order[k]`` becomes particle k."""
        moved = self.take(order)
        for f in fields(self):
            setattr(self, f.name, getattr(moved, f.name))

    def put(self, idx: np.ndarray, part: ParticleSet) -> None:
        """Write the state of `part` (x, v, p and the extras) back to the particles `idx`;
        extras `part` holds and this set does not get zero elsewhere."""
        self.x[idx], self.v[idx], self.p[idx] = part.x, part.v, part.p
        for k, v in part.extra.items():
            if k not in self.extra or self.extra[k].shape[1:] != v.shape[1:]:
                self.extra[k] = np.zeros((self.n, *v.shape[1:]), dtype=v.dtype)
            self.extra[k][idx] = v

    def check(self, dim: int) -> ParticleSet:
        """Refuse an inconsistent set, naming the array and the particles; returns self.

        Every array has n rows and the shape of its field (x, v, normal (n, dim); p,
        rho, m, kind, wall (n,)); every value is finite; rho and m are positive; kind
        holds known kinds and at least one fluid particle; no two particles share a
        position (a pair at distance 0 has no direction: its kernel gradient is
        undefined).  What a scene adds (no fluid inside a wall) is
        :func:`isph.flow.build.check_particles`.
        """
        x = np.asarray(self.x)
        if x.ndim != 2 or x.shape[1] != dim:
            raise InputError(f"particle array x has shape {x.shape}; expected (n, {dim})")
        n = x.shape[0]
        if n == 0:
            raise InputError("particle array x is empty: no particles")
        shapes = {"v": (n, dim), "normal": (n, dim), "p": (n,), "rho": (n,), "m": (n,),
                  "kind": (n,), "wall": (n,)}  # fmt: skip
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise InputError(f"particle array {name} has shape {got}; expected {shape}")
        for name in ("x", "v", "p", "rho", "m", "normal"):
            bad = self.non_finite(name)
            if bad.size:
                raise InputError(f"particle array {name} is not finite at {particle_list(bad)}")
        for name in ("rho", "m"):
            bad = np.flatnonzero(~(np.asarray(getattr(self, name)) > 0))
            if bad.size:
                raise InputError(f"particle array {name} is not positive at {particle_list(bad)}")
        bad = np.flatnonzero(~np.isin(self.kind, list(KIND_NAMES)))
        if bad.size:
            raise InputError(
                f"particle array kind holds unknown kinds at {particle_list(bad)}; valid: "
                + ", ".join(f"{k} ({name})" for k, name in KIND_NAMES.items())
            )
        if not (self.kind == FLUID).any():
            raise InputError("particle array kind has no fluid particle")
        _, group, count = np.unique(x, axis=0, return_inverse=True, return_counts=True)
        same = np.flatnonzero(count[group.ravel()] > 1)
        if same.size:
            raise InputError(f"particle array x: {particle_list(same)} share a position")
        return self

    def non_finite(self, name: str) -> np.ndarray:
        """Indices of the particles whose array `name` holds NaN or inf."""
        values = np.asarray(getattr(self, name), dtype=float).reshape(self.n, -1)
        return np.flatnonzero(~np.isfinite(values).all(axis=1))

    def check_finite(self) -> str | None:
        """Name of the first state array holding NaN/inf, or None."""
        for name in ("x", "v", "p"):
            if not np.isfinite(getattr(self, name)).all():
                return name
        return None

    @staticmethod
    def assemble(
        dim: int,
        blocks: list[tuple[np.ndarray, int, np.ndarray | None, int]],
        rho0: float,
        volume: float,
    ) -> ParticleSet:
        """Concatenate generated blocks ``(points, kind, normals, wall_index)``."""
        xs, kinds, normals, walls = [], [], [], []
        for pts, kind, nrm, wall in blocks:
            xs.append(pts)
            kinds.append(np.full(pts.shape[0], kind, dtype=np.int8))
            normals.append(np.zeros_like(pts) if nrm is None else nrm)
            walls.append(np.full(pts.shape[0], wall, dtype=np.int8))
        x = np.concatenate(xs).reshape(-1, dim)
        n = x.shape[0]
        return ParticleSet(
            x=np.ascontiguousarray(x),
            v=np.zeros((n, dim)),
            p=np.zeros(n),
            rho=np.full(n, rho0),
            m=np.full(n, rho0 * volume),
            kind=np.concatenate(kinds),
            normal=np.concatenate(normals).reshape(-1, dim),
            wall=np.concatenate(walls),
        )
