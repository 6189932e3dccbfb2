"""The particles of a scene: fluid regions on the lattice, wall layers behind the walls."""

from __future__ import annotations

import warnings
from collections.abc import Collection

import numpy as np

from ..errors import InputError, particle_list
from ..geometry import SIDES, box_walls, jitter, lattice, side_axis
from ..particles import FLUID, WALL, ParticleSet
from ..shapes import Box
from .physics import Physics
from .projection import wrap
from .scene import Scene
from .solids import FLUID_GAP, solid_layers, trim_fluid
from .walls import inside_walls

__all__ = ["apply_initial_fields", "build_particles", "check_particles", "fluid_points"]


def build_particles(scene: Scene, physics: Physics) -> ParticleSet:
    """The fluid regions on the lattice and the wall particles behind each wall.

    Wall particles continue the lattice ``scene.wall_layers`` spacings beyond
    every wall face; each belongs to one wall (corner blocks to the first side
    of :data:`~isph.geometry.SIDES` they lie beyond) and carries that wall's
    outward normal.
    """
    dx, d = scene.dx, scene.dim
    fluid = fluid_points(scene)
    if scene.initial_position is not None:
        fluid = np.asarray(scene.initial_position(fluid), dtype=float)
        if fluid.ndim != 2 or fluid.shape[1] != d:
            raise InputError(
                f"scene.initial_position must return an (n, {d}) array; got {fluid.shape}"
            )
    if scene.solids:
        fluid, removed = trim_fluid(fluid, scene.solids, dx)
        if removed:
            warnings.warn(
                "scene.fluid overlaps solids: " + ", ".join(
                    f"{n} lattice points inside or within {FLUID_GAP:g} dx of {name}"
                    for name, n in removed.items()) + " not built",
                stacklevel=2,
            )  # fmt: skip
        if fluid.shape[0] == 0:
            raise InputError("scene.fluid lies entirely inside the solids")
    blocks = [(fluid, FLUID, None, -1)]
    owner = np.zeros(0, dtype=int)
    if scene.walls:
        lo, hi = _through_open_sides(scene, physics)
        _, _, _, dummy, owner = box_walls(lo, hi, dx, scene.walls, scene.wall_layers)
        normals = np.zeros_like(dummy)
        for k, side in enumerate(SIDES[: 2 * d]):
            a, sgn = side_axis(side)
            normals[owner == k, a] = sgn
        blocks.append((dummy, WALL, normals, -1))
    if scene.solids:
        solid_x, solid_owner, solid_normals = solid_layers(
            scene.solids, dx, scene.wall_layers, scene.lo, scene.hi
        )
        blocks.append((solid_x, WALL, solid_normals, -1))
        owner = np.concatenate([owner, solid_owner])
    for points, kind, label in physics.buffer_particles():
        blocks.append((points, kind, None, label))
    ps = ParticleSet.assemble(d, blocks, scene.rho0, dx**d)
    ps.wall[fluid.shape[0] : fluid.shape[0] + owner.size] = owner
    if scene.jitter > 0:
        f = ps.fluid
        moved = jitter(ps.x[f], dx, scene.jitter, seed=1)
        wrap(moved, scene, physics.periodic_axes(d))
        ps.x[f] = moved
    return apply_initial_fields(ps, scene)


def _through_open_sides(scene: Scene, physics: Physics) -> tuple[np.ndarray, np.ndarray]:
    """The box the walls are built on: the domain's, run on through the buffers of the
    open faces (so that the fluid beside an inflow or outflow sees the walls)."""
    lo, hi = np.array(scene.lo, float), np.array(scene.hi, float)
    for side, depth in physics.open_sides().items():
        a, sgn = side_axis(side)
        if sgn > 0:
            hi[a] += depth
        else:
            lo[a] -= depth
    return lo, hi


def apply_initial_fields(ps: ParticleSet, scene: Scene) -> ParticleSet:
    """The scene's ``initial_velocity`` and ``initial_pressure`` on the fluid particles
    of `ps` (in place; built or given: both start from them); returns `ps`."""
    f = ps.fluid
    for name, field in (("initial_velocity", "v"), ("initial_pressure", "p")):
        fn = getattr(scene, name)
        if fn is None:
            continue
        value = np.asarray(fn(ps.x[f]), dtype=float)
        target = getattr(ps, field)
        if value.shape != target[f].shape or not np.isfinite(value).all():
            raise InputError(f"scene.{name} must return finite values of shape "
                             f"{target[f].shape}; got {value.shape}")  # fmt: skip
        target[f] = value
    return ps


def fluid_points(scene: Scene) -> np.ndarray:
    """The fluid regions' lattice points, in the order of the regions: a box's own
    cell-centred lattice (every box scene's particles), any other shape's points of
    the domain's lattice (:meth:`isph.shapes.Shape.fill`); a point two regions share
    is kept once."""
    window = (scene.lo, scene.hi)
    parts = [lattice(shape.lo, shape.hi, scene.dx) if isinstance(shape, Box)
             else shape.fill(scene.dx, scene.lo, window) for shape in scene.fluid]  # fmt: skip
    for k, part in enumerate(parts):
        if part.shape[0] == 0:
            raise InputError(f"scene.fluid[{k}] holds no lattice point (dx = {scene.dx:g})")
    points = np.concatenate(parts)
    if len(parts) > 1:
        key = np.rint((points - scene.lo) / (1e-6 * scene.dx)).astype(np.int64)
        _, first = np.unique(key, axis=0, return_index=True)
        if first.size < points.shape[0]:
            points = points[np.sort(first)]
    return points


def check_particles(ps: ParticleSet, scene: Scene, moving: Collection[int] = ()) -> ParticleSet:
    """Refuse a particle set a run of `scene` cannot start from, naming the array and
    the particles (:meth:`ParticleSet.check`, with the scene's dimension), or the
    wall or solid fluid particles lie beyond or inside; returns `ps`.  The solids
    listed in `moving` are not checked: a resumed state's are not where the scene
    gives them (the run's invariant check places them)."""
    ps.check(scene.dim)
    volume = ps.m[ps.fluid] / ps.rho[ps.fluid]
    cell = scene.dx**scene.dim
    off = np.flatnonzero(~((volume > 0.5 * cell) & (volume < 2 * cell)))
    if off.size:
        raise InputError(
            f"particle arrays m / rho: fluid {particle_list(np.flatnonzero(ps.fluid)[off])} "
            f"have volumes {volume[off[0]]:.3g}..., not within a factor 2 of dx^{scene.dim} = "
            f"{cell:.3g} (the kernel's h follows dx)"
        )
    solids = [s for k, s in enumerate(scene.solids) if k not in moving]
    for side, inside in inside_walls(ps, scene.walls, scene.dx, solids).items():
        raise InputError(f"particle array x: fluid {particle_list(inside)} inside the {side}")
    return ps
