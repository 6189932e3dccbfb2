"""Particle order: keep particles that are neighbours in space close in memory.

A Lagrangian run starts in lattice order, where a particle's neighbours sit a few
places from it in every array.  The flow scatters them: after t = 39 of the cavity
at Re 3200 (nx 100) the neighbour counts were unchanged but the step took 0.25-0.30 s
against 0.11 s at its start, the sparse products and AMG sweeps now reading across
memory.  Every :data:`REORDER_EVERY` steps the particles are therefore sorted along
a Morton (Z-order) curve [1]_, with the step's per-particle memory permuted alike
(:meth:`isph.flow.projection.state.StepState.permuted`); ``extra["id"]`` keeps each
particle's original index for observers and output that follow particles.  Measured
in ``docs/benchmarks.md`` ("Particle order in long runs").

.. [1] G. M. Morton, "A computer oriented geodetic data base and a new technique in
   file sequencing", IBM technical report (1966).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..poisson.partition import morton_codes

if TYPE_CHECKING:
    from .simulation import Simulation

__all__ = ["REORDER_EVERY", "reorder_if_due", "spatial_order"]

#: steps between two sorts (a sort costs about one step's neighbour search)
REORDER_EVERY = 100


def spatial_order(x: np.ndarray) -> np.ndarray:
    """The permutation that sorts the points `x` (n, d) along a Morton curve."""
    return np.argsort(morton_codes(x), kind="stable")


def reorder_if_due(sim: Simulation) -> bool:
    """Sort `sim`'s particles (and its step memory) if a moving-particle run has taken
    a multiple of :data:`REORDER_EVERY` steps; returns whether it did.  Fixed-frame
    runs keep their order (their particles do not move)."""
    if sim.physics.fixed_frame or sim.steps == 0 or sim.steps % REORDER_EVERY:
        return False
    order = spatial_order(sim.particles.x)
    sim.particles.permute(order)
    sim.step_state = sim.step_state.permuted(order)
    sim.physics.permute(order)
    return True
