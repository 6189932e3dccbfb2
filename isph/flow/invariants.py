"""Invariants checked after every step (the debug check of a run).

:class:`InvariantCheck` is an observer of :class:`isph.flow.simulation.Simulation`:
after each step it checks what must hold exactly, whatever the flow does:

* mass is conserved exactly: the fluid particles and their masses are those of
  the start, bit for bit (with open boundaries: of the start and of those that
  entered, less those that left, ``extra["open"]``);
* no NaN or inf in positions, velocities or pressures;
* no fluid particle inside a wall: every fluid coordinate on the fluid side of
  every wall face (:func:`isph.flow.walls.inside_walls`; the step holds particles a
  quarter spacing inside).

A violation raises :class:`InvariantError` naming the step, the time and the
particles (by ``extra["id"]``, their index at the start: moving particles are
re-sorted, :mod:`isph.flow.order`), so the driver stops the run with the last good state saved.
``isph run CASE --check-invariants`` (or ``sim.observers.append(InvariantCheck(sim))``)
turns it on; it costs a few array passes a step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import SolverBreakdownError, particle_list
from ..particles import FLUID
from .walls import inside_walls

if TYPE_CHECKING:
    from .simulation import Simulation

__all__ = ["InvariantCheck", "InvariantError"]


class InvariantError(SolverBreakdownError):
    """A step broke an exact invariant (mass, finiteness, walls)."""


class InvariantCheck:
    """Observer: check the invariants after every step of `sim` (see the module)."""

    def __init__(self, sim: Simulation) -> None:
        self.fluid, self.mass = self._fluid_masses(sim.particles)

    @staticmethod
    def _fluid_masses(ps) -> tuple[np.ndarray, np.ndarray]:
        """(ids of the fluid particles, their masses), in id order (the particles'
        order changes when a run re-sorts them, :mod:`isph.flow.order`)."""
        fluid = np.flatnonzero(ps.kind == FLUID)
        ids = ps.extra["id"][fluid]  # every Simulation's particles carry ids
        o = np.argsort(ids, kind="stable")
        return ids[o], ps.m[fluid][o]

    def __call__(self, sim: Simulation, record: object = None) -> None:
        ps, scene = sim.particles, sim.scene
        where = f"after step {sim.steps} (t = {sim.t:.6g})"
        if "open" in ps.extra:  # open boundaries: the fluid that entered and left
            self._exchange(ps)
        fluid, mass = self._fluid_masses(ps)
        if not np.array_equal(fluid, self.fluid):
            raise InvariantError(
                f"mass not conserved {where}: {fluid.size} fluid particles, {self.fluid.size} "
                "at the start"
            )
        changed = np.flatnonzero(mass != self.mass)
        if changed.size:
            raise InvariantError(
                f"mass not conserved {where}: the mass of {particle_list(fluid[changed])} changed"
            )
        for name in ("x", "v", "p"):
            bad = ps.non_finite(name)
            if bad.size:
                raise InvariantError(f"non-finite {name} {where} at {_named(ps, bad)}")
        solids = sim.physics.place_solids(scene.solids, sim.t)
        for side, inside in inside_walls(ps, scene.walls, scene.dx, solids).items():
            raise InvariantError(f"fluid inside the {side} {where}: {_named(ps, inside)}")


    def _exchange(self, ps) -> None:
        """Take the step's exchange through open boundaries into the expected fluid:
        the particles that left it (``extra["open"]`` -1) out, those that entered (+1)
        in, with their masses."""
        flag, ids = ps.extra["open"], ps.extra["id"]
        keep = ~np.isin(self.fluid, ids[flag == -1])
        entered = np.flatnonzero(flag == 1)
        fluid = np.concatenate([self.fluid[keep], ids[entered]])
        mass = np.concatenate([self.mass[keep], ps.m[entered]])
        o = np.argsort(fluid, kind="stable")
        self.fluid, self.mass = fluid[o], mass[o]


def _named(ps, idx: np.ndarray) -> str:
    """The particles `idx` (places in the arrays) named by their ids."""
    return particle_list(ps.extra["id"][idx])
