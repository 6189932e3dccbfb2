"""Taylor-Green vortex: periodic unit square, Re = 100, against the analytic decay.

u = -e^{bt} cos(2 pi x) sin(2 pi y), v = e^{bt} sin(2 pi x) cos(2 pi y),
b = -8 pi^2 / Re; the kinetic energy decays as e^{2bt}.  Lagrangian particles
with Fickian shifting; the initial lattice is perturbed by +-dx/20 (a perfect
lattice is a symmetric equilibrium that no pairwise shifting law can move, so
the uniform strain at the hyperbolic points would align it and the run would
break down near t = 0.17).  :class:`EnergyLog` records the energy and the
error, :func:`validate` gives the L1 velocity error at the end and the
decay-rate error, :func:`figures` writes ``energy.csv`` (t, ke, ke_exact,
l1_velocity) and a plot.  The runnable script is ``cases/taylor_green.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...io import write_csv
from ..figures import plot_panels, render_field, run_figures

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = [
    "PERTURBATION",
    "EnergyLog",
    "exact_pressure",
    "exact_velocity",
    "figures",
    "l1_error",
    "make_scene",
    "validate",
]

PERTURBATION = 0.1  # jitter amplitude in dx (uniform in +-0.05 dx)


def exact_velocity(x: np.ndarray, t: float, re: float) -> np.ndarray:
    """The analytic velocity (n, 2) at points `x` (n, 2) and time `t`, Reynolds number `re`."""
    b = -8.0 * np.pi**2 / re
    c = np.exp(b * t)
    return (
        c
        * np.c_[
            -np.cos(2 * np.pi * x[:, 0]) * np.sin(2 * np.pi * x[:, 1]),
            np.sin(2 * np.pi * x[:, 0]) * np.cos(2 * np.pi * x[:, 1]),
        ]
    )


def exact_pressure(x: np.ndarray, t: float, re: float) -> np.ndarray:
    """The analytic pressure (n,) at points `x` (n, 2) and time `t`, Reynolds number `re`."""
    b = -8.0 * np.pi**2 / re
    return -0.25 * np.exp(2 * b * t) * (np.cos(4 * np.pi * x[:, 0]) + np.cos(4 * np.pi * x[:, 1]))


def make_scene(nx: int = 50, re: float = 100.0, t_end: float = 2.0) -> Scene:
    """The vortex scene: doubly periodic, started from the analytic state at t = 0.

    Parameters
    ----------
    nx : int
        Particles across the unit square.
    re : float
        Reynolds number (nu = 1 / re).
    t_end : float
        End time.

    Returns
    -------
    Scene
    """

    def velocity(x):
        return exact_velocity(x, 0.0, re)

    def pressure(x):
        return exact_pressure(x, 0.0, re)

    return Scene(
        name="taylor_green",
        dim=2,
        dx=1.0 / nx,
        domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        effects={
            "viscosity": {"nu": 1.0 / re},
            "periodic": {"axes": ["x", "y"]},
            "shifting": {"A": 6.0, "max_shift": 0.25, "speed": "local"},
        },
        time=TimeSettings(t_end=t_end),
        output=OutputSettings(every=0.1),
        initial_velocity=velocity,
        initial_pressure=pressure,
        jitter=PERTURBATION,
    )


def l1_error(sim: Simulation, re: float) -> float:
    """PySPH's measure: mean | |u| - |u_exact| | / max |u_exact|."""
    ps = sim.particles
    speed = np.linalg.norm(ps.v, axis=1)
    exact = np.linalg.norm(exact_velocity(ps.x, sim.t, re), axis=1)
    return float(np.abs(speed - exact).mean() / exact.max())


class EnergyLog:
    """Observer: t, ke, ke_exact, l1 after every step.

    Parameters
    ----------
    re : float
        Reynolds number of the run.
    """

    def __init__(self, re: float) -> None:
        self.re = re
        self.rows: list[tuple[float, float, float, float]] = []

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        ke0 = 0.25  # (1/2) int |u|^2 over the unit square
        exact = ke0 * np.exp(-16 * np.pi**2 * sim.t / self.re)
        self.rows.append((sim.t, record.kinetic_energy, exact, l1_error(sim, self.re)))


def validate(sim: Simulation, log: EnergyLog) -> dict[str, Any]:
    """The L1 velocity error at the end and the energy's decay rate against the exact one.

    Parameters
    ----------
    sim : Simulation
    log : EnergyLog
        The run's observer; the rate is fitted over its last 90 % in time.

    Returns
    -------
    dict
        ``l1_velocity``, ``decay_rate``, ``decay_rate_exact``, ``decay_rate_error``.
    """
    t, ke = np.array([r[0] for r in log.rows]), np.array([r[1] for r in log.rows])
    late = t >= 0.1 * t[-1]
    rate = float(np.polyfit(t[late], np.log(ke[late]), 1)[0])
    exact = -16 * np.pi**2 / log.re
    return {
        "l1_velocity": l1_error(sim, log.re),
        "decay_rate": rate,
        "decay_rate_exact": exact,
        "decay_rate_error": abs(rate / exact - 1.0),
    }


def figures(sim: Simulation, out: Path, log: EnergyLog) -> None:
    """Write energy.csv, its plot against the exact decay, the speed field and an
    animation of the frames into `out`."""
    render_field(sim, "speed", out / "field_speed.png")
    run_figures(out, records=sim.records)
    rows = np.array(log.rows)
    write_csv(out / "energy.csv", {"t": rows[:, 0], "ke": rows[:, 1], "ke_exact": rows[:, 2],
                                   "l1_velocity": rows[:, 3]})  # fmt: skip
    t = rows[:, 0]
    plot_panels(out / "energy.png", [
        {"computed": {"isph": (t, rows[:, 1])}, "reference": {"exact": (t, rows[:, 2])},
         "reference_lines": True, "logy": True, "xlabel": "t", "ylabel": "kinetic energy",
         "title": "Taylor-Green decay"},
        {"computed": {"isph": (t, rows[:, 3])}, "xlabel": "t", "ylabel": "L1 velocity error",
         "title": "error"},
    ], size=(10, 4), dpi=120)  # fmt: skip
