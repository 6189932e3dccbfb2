"""Stokes flow through a square array of cylinders: the drag against Sangani & Acrivos.

One cylinder of solid fraction Phi (radius sqrt(Phi / pi)) at the centre of the
periodic unit cell, the fluid (rho = mu = 1) driven along x by a uniform acceleration
a = 1, no inertia to speak of (Re = U L / nu < 0.1).  At steady state the drag per
unit length balances the driving force; the dimensionless drag is

    K = rho a L^2 / ((1 - Phi) mu U),

U the mean x-velocity over the fluid: the quantity of Table 1 of Sangani & Acrivos
(Int. J. Multiphase Flow 8 (1982) 193), as Basilisk's test ``src/test/cylinders.c``
compares it (the table: ``reference/sangani_acrivos_cylinders.csv``).  :func:`validate`
also gives the drag that :mod:`isph.flow.forces` integrates over the cylinder's
surface, against the driving force on the fluid (rho a times its area), which it must
equal at steady state.  The runnable script is ``cases/periodic_cylinders.py``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...flow.solids import Solid
from ...shapes import Sphere
from .tables import read_table

if TYPE_CHECKING:
    from ...flow.simulation import Simulation

__all__ = ["make_scene", "reference_drag", "validate"]

TABLE = "sangani_acrivos_cylinders.csv"


def reference_drag(phi: float) -> float:
    """K of Sangani & Acrivos at solid fraction `phi` (a row of their table)."""
    table = read_table(TABLE)
    if table is None:
        raise FileNotFoundError(f"the reference table {TABLE} is not installed")
    row = np.flatnonzero(np.isclose(table[:, 0], phi))
    if row.size == 0:
        raise ValueError(f"solid fraction {phi} is not in the table ({table[:, 0].tolist()})")
    return float(table[row[0], 1])


def make_scene(nx: int = 40, phi: float = 0.2, t_end: float = 0.6) -> Scene:
    """The unit cell with its cylinder, `nx` particles across, to `t_end` (the flow is
    steady to 1e-4 by 0.3 at Phi = 0.2, later at smaller Phi)."""
    r = math.sqrt(phi / math.pi)
    return Scene(
        name="periodic_cylinders",
        dim=2,
        dx=1.0 / nx,
        domain=((-0.5, -0.5), (0.5, 0.5)),
        fluid=[FluidBlock((-0.5, -0.5), (0.5, 0.5))],
        solids=[Solid(Sphere((0.0, 0.0), r), name="cylinder")],
        effects={
            "gravity": {"g": (1.0, 0.0)},
            "viscosity": {"nu": 1.0},
            "periodic": {"axes": ["x", "y"]},
        },
        time=TimeSettings(t_end=t_end),
        output=OutputSettings(every=t_end / 4),
    )


def validate(sim: Simulation, phi: float) -> dict[str, Any]:
    """K against Sangani & Acrivos and the surface-integrated drag against the driving
    force; ``steady``: the relative change of U over the last tenth of the run."""
    ps = sim.particles
    f = ps.fluid
    U = float(ps.v[f, 0].mean())
    K = 1.0 / ((1.0 - phi) * U)
    ref = reference_drag(phi)
    rec = sim.records[-1]
    drag = rec.forces.get("cylinder.pressure.x", 0.0) + rec.forces.get("cylinder.viscous.x", 0.0)
    driving = float(f.sum()) * sim.scene.dx**2  # rho a times the fluid's area
    then = sim.records[len(sim.records) - max(1, len(sim.records) // 10)].kinetic_energy
    return {
        "K": K,
        "K_reference": ref,
        "K_error": K / ref - 1.0,
        "surface_drag": drag,
        "driving_force": driving,
        "surface_drag_error": drag / driving - 1.0,
        "steady": abs(rec.kinetic_energy / then - 1.0) / 2,  # KE ~ U^2
    }
