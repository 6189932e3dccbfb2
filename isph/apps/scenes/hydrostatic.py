"""A tank at rest under gravity: pressure against rho g (H - y), particles at rest.

Water column H = 1 m in a tank 1 m wide (walls left, right, bottom; free
surface on top), g = 9.81; in 3D the tank is 1 m deep too.  :class:`MaxSpeed`
records the largest speed during the run, :func:`validate` gives the largest
pressure error over rho g H below 0.9 H and the largest speed over sqrt(g H),
:func:`figures` writes ``pressure.csv`` (y, p, p_exact) and a plot.  The
runnable scripts are ``cases/hydrostatic.py`` and ``cases/hydrostatic_3d.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...io import write_csv
from ..figures import plot_comparison, render_field, run_figures

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = [
    "RHO",
    "WIDTH",
    "G",
    "H",
    "MaxSpeed",
    "figures",
    "hydrostatic_pressure",
    "make_scene",
    "validate",
]

G, H, WIDTH, RHO = 9.81, 1.0, 1.0, 1000.0


def make_scene(nx: int = 20, t_end: float = 10.0, dim: int = 2) -> Scene:
    """The tank scene, started at rest with the hydrostatic pressure.

    Parameters
    ----------
    nx : int
        Particles across the tank's width.
    t_end : float
        End time in seconds.
    dim : {2, 3}

    Returns
    -------
    Scene
        Named ``hydrostatic`` (2D) or ``hydrostatic_3d``.
    """
    dx = WIDTH / nx
    lo, hi = (0.0,) * dim, (WIDTH,) * (dim - 1) + (1.5 * H,)
    g = (0.0,) * (dim - 1) + (-G,)
    walls = ("x-", "x+", "y-") if dim == 2 else ("x-", "x+", "y-", "y+", "z-")
    return Scene(
        name="hydrostatic" if dim == 2 else "hydrostatic_3d",
        dim=dim,
        dx=dx,
        rho0=RHO,
        domain=(lo, hi),
        fluid=[FluidBlock(lo, (WIDTH,) * (dim - 1) + (H,))],
        walls=walls,
        effects={"gravity": {"g": g}, "viscosity": {"nu": 1e-2}, "free_surface": {}},
        time=TimeSettings(t_end=t_end),
        output=OutputSettings(every=1.0),
        initial_pressure=hydrostatic_pressure,
    )


def hydrostatic_pressure(x: np.ndarray) -> np.ndarray:
    """rho g (H - y): the tank starts at rest in equilibrium."""
    return RHO * G * (H - x[:, -1])


class MaxSpeed:
    """Observer: the largest fluid speed seen during the run."""

    def __init__(self) -> None:
        self.value = 0.0

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        f = sim.particles.fluid
        self.value = max(self.value, float(np.linalg.norm(sim.particles.v[f], axis=1).max()))


def validate(sim: Simulation, speed: MaxSpeed) -> dict[str, float]:
    """The pressure against rho g (H - y) below 0.9 H, and the largest speed.

    Parameters
    ----------
    sim : Simulation
    speed : MaxSpeed
        The run's observer.

    Returns
    -------
    dict
        ``max_pressure_error_over_rho_g_H``, ``max_speed_over_sqrt_gH``.
    """
    ps = sim.particles
    f = ps.fluid
    y = ps.x[f, -1]
    exact = RHO * G * (H - y)
    deep = y < 0.9 * H
    return {
        "max_pressure_error_over_rho_g_H": float(
            np.abs(ps.p[f] - exact)[deep].max() / (RHO * G * H)
        ),
        "max_speed_over_sqrt_gH": speed.value / np.sqrt(G * H),
    }


def figures(sim: Simulation, out: Path) -> None:
    """Write pressure.csv, its plot against rho g (H - y), the pressure field and an
    animation of the frames into `out`."""
    render_field(sim, "pressure", out / "field_pressure.png")
    run_figures(out, "pressure", records=sim.records)
    ps = sim.particles
    f = ps.fluid
    y, p = ps.x[f, -1], ps.p[f]
    o = np.argsort(y)
    write_csv(out / "pressure.csv", {"y": y[o], "p": p[o], "p_exact": RHO * G * (H - y[o])})
    plot_comparison(
        out / "pressure.png", {"isph": (p / 1e3, y)},
        {"rho g (H - y)": (RHO * G * (H - np.r_[0, H]) / 1e3, [0, H])},
        reference_lines=True, computed_markers=True, size=(5, 4.5), dpi=120,
        xlabel="p [kPa]", ylabel="y [m]", title=f"hydrostatic tank, t = {sim.t:.2f} s",
    )  # fmt: skip
