"""Dam break: a water column L wide and 2L high collapsing in a tank 4L wide.

Surge-front position Z = z/L against T = t sqrt(2 g / L), compared with the
experiment of Koshizuka & Oka (1996) (``reference/dambreak_front.csv``) up
to the impact on the far wall.  Free surface, gravity, walls, shifting; the
column starts at rest in hydrostatic equilibrium.  In 3D the column spans the
tank's width, :data:`WIDTH_3D`.  :class:`FrontLog` records the front and the
particles that left the tank, :func:`validate` gives the front errors
(absolute and relative RMS) and whether every particle stayed in the tank,
:func:`figures` writes ``front.csv`` (T, Z) and a plot.  The front is the
largest x of the fluid particles that belong to the main body (at least 8
neighbours), so a detached droplet does not count.  The runnable scripts are
``cases/dam_break.py`` and ``cases/dam_break_3d.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import InputError
from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...flow.solids import Solid
from ...flow.walls import inside_walls
from ...io import write_csv
from ...neighbours import find_neighbours
from ...shapes import Box
from ..figures import plot_comparison, render_field, run_figures
from .tables import read_table

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = [
    "FRONT_TABLE",
    "RHO",
    "T_IMPACT",
    "T_SCALE",
    "WIDTH_3D",
    "FrontLog",
    "G",
    "L",
    "column_at_rest",
    "figures",
    "front",
    "make_scene",
    "reference",
    "validate",
]

L, G, RHO = 1.0, 9.81, 1000.0
T_SCALE = np.sqrt(L / (2 * G))  # t = T * T_SCALE
T_IMPACT = 3.1  # the last reference point before the surge meets the far wall (T = 3.096)
WIDTH_3D = 0.5 * L
FRONT_TABLE = "dambreak_front.csv"  # Koshizuka & Oka (1996): T, Z
#: the obstacle of ``make_scene(obstacle=True)``: x from 2.4 L to 2.6 L, up to 0.4 L
#: (in the floor: the box reaches below it, into the floor's wall layers)
OBSTACLE = ((2.4 * L, 0.0), (2.6 * L, 0.4 * L))


def make_scene(nx: int = 20, t_end_T: float = 8.0, dim: int = 2, obstacle: bool = False) -> Scene:
    """The dam-break scene, the column at rest with its hydrostatic pressure.

    Parameters
    ----------
    nx : int
        Particles across the initial column width L.
    t_end_T : float
        End time in units of T = t sqrt(2 g / L).
    dim : {2, 3}
    obstacle : bool
        A box OBSTACLE on the floor in the surge's path (solid ``obstacle``).

    Returns
    -------
    Scene
        Named ``dam_break`` (2D), ``dam_break_3d`` or ``dam_break_obstacle``.
    """
    across = () if dim == 2 else (WIDTH_3D,)
    walls = ("x-", "x+", "y-") if dim == 2 else ("x-", "x+", "y-", "y+", "z-")
    name = "dam_break" if dim == 2 else "dam_break_3d"
    solids = []
    if obstacle:
        if dim != 2:
            raise InputError("the dam break's obstacle is 2D only (dim = 2)")
        (x0, _), (x1, top) = OBSTACLE
        solids = [Solid(Box((x0, -L), (x1, top)), name="obstacle")]
        name = "dam_break_obstacle"
    return Scene(
        name=name,
        solids=solids,
        dim=dim,
        dx=L / nx,
        rho0=RHO,
        domain=((0.0,) * dim, (4 * L, *across, 3 * L)),
        fluid=[FluidBlock((0.0,) * dim, (L, *across, 2 * L))],
        walls=walls,
        effects={
            "gravity": {"g": (0.0,) * (dim - 1) + (-G,)},
            "viscosity": {"nu": 1e-6},
            "free_surface": {},
            "shifting": {"A": 4.0, "max_shift": 0.25},
        },
        time=TimeSettings(t_end=t_end_T * T_SCALE, cfl=0.15, force=0.05),
        output=OutputSettings(every=0.25 * T_SCALE),
        initial_pressure=column_at_rest,
    )


def column_at_rest(x: np.ndarray) -> np.ndarray:
    """rho g (2L - z): the column stands in equilibrium before the gate goes."""
    return RHO * G * (2 * L - x[:, -1])


def front(sim: Simulation) -> float:
    """The surge front Z = x / L of the main body (fluid particles with >= 8 neighbours)."""
    ps = sim.particles
    f = np.flatnonzero(ps.fluid)
    nl = find_neighbours(ps.x[f], sim.scene.h, support=2.0)
    body = nl.counts() >= 8
    return float(ps.x[f[body], 0].max() / L) if body.any() else float("nan")


class FrontLog:
    """Observer: the front every 0.05 T, and the fluid particles ever found outside
    the tank (beyond a wall face) or inside a solid (at most, in one step)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, float]] = []
        self.next = 0.0
        self.escaped = 0
        self.in_solids = 0

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        T = sim.t / T_SCALE
        ps, scene = sim.particles, sim.scene
        x = ps.x[ps.fluid]
        outside = (x[:, 0] < 0) | (x[:, 0] > 4 * L) | (x[:, -1] < 0)
        if scene.dim == 3:
            outside |= (x[:, 1] < 0) | (x[:, 1] > WIDTH_3D)
        self.escaped = max(self.escaped, int(outside.sum()))
        inside = inside_walls(ps, (), scene.dx, scene.solids)
        self.in_solids = max(self.in_solids, sum(i.size for i in inside.values()))
        if T >= self.next - 1e-9:
            self.rows.append((T, front(sim)))
            self.next += 0.05


def reference() -> np.ndarray | None:
    """Koshizuka & Oka's front, columns T and Z (None if the table is absent)."""
    return read_table(FRONT_TABLE, usecols=(1, 2))


def validate(sim: Simulation, log: FrontLog) -> dict[str, Any]:
    """Front errors against Koshizuka & Oka up to the impact (T <= T_IMPACT).

    Parameters
    ----------
    sim : Simulation
    log : FrontLog
        The run's observer.

    Returns
    -------
    dict
        ``front_rms_error``, ``front_max_error``, ``front_relative_rms_error``,
        ``T_end`` and ``particles_outside_tank``; empty without a reference or a
        logged front.
    """
    ref = reference()
    if ref is None or not log.rows:
        return {}
    rows = np.array(log.rows)
    inside = (ref[:, 0] <= rows[-1, 0] + 1e-9) & (ref[:, 0] <= T_IMPACT)
    if sim.scene.solids:  # the experiment had no obstacle: compare until the front nears it
        inside &= ref[:, 1] <= OBSTACLE[0][0] / L - 0.1
    z = np.interp(ref[inside, 0], rows[:, 0], rows[:, 1])
    rel = (z - ref[inside, 1]) / ref[inside, 1]
    return {
        "front_rms_error": float(np.sqrt(np.mean((z - ref[inside, 1]) ** 2))),
        "front_max_error": float(np.abs(z - ref[inside, 1]).max()),
        "front_relative_rms_error": float(np.sqrt(np.mean(rel**2))),
        "T_end": float(rows[-1, 0]),
        "particles_outside_tank": log.escaped,
        **_obstacle_rows(sim, log),
    }


def _obstacle_rows(sim: Simulation, log: FrontLog) -> dict[str, Any]:
    """With the obstacle: the most fluid particles ever inside it and the largest
    horizontal force on it (N per unit width; the pressure and viscous parts)."""
    if not sim.scene.solids:
        return {}
    fx = [r.forces.get("obstacle.pressure.x", 0.0) + r.forces.get("obstacle.viscous.x", 0.0)
          for r in sim.records]  # fmt: skip
    return {"fluid_in_obstacle": log.in_solids, "peak_force_x": float(max(fx, default=0.0))}


def figures(sim: Simulation, out: Path, log: FrontLog) -> None:
    """Write front.csv, its plot against the experiment, the speed field, a strip of
    five snapshots, an animation of the frames and the energy books (energy.png)
    into `out`."""
    render_field(sim, "speed", out / "field_speed.png")
    run_figures(out, strip=5, time_label=lambda t: f"T = {t / T_SCALE:.2f}", records=sim.records)
    rows = np.array(log.rows) if log.rows else np.zeros((0, 2))
    write_csv(out / "front.csv", {"T": rows[:, 0], "Z": rows[:, 1]})
    ref = reference()
    plot_comparison(
        out / "front.png", {"isph": (rows[:, 0], rows[:, 1])},
        {"Koshizuka & Oka 1996": (ref[:, 0], ref[:, 1])} if ref is not None else None,
        xlabel="T = t sqrt(2g/L)", ylabel="Z = z/L", title="dam-break surge front", dpi=120,
    )  # fmt: skip
