"""Start-up plane Poiseuille flow (Morris, Fox & Zhu 1997) against the series solution.

Water between walls y = 0 and y = L = 1 mm, driven by a body force
F = 2e-4 m/s^2 (nu = 1e-6 m^2/s, u_max = F L^2 / (8 nu) = 2.5e-5 m/s),
periodic along x.  :class:`Profiles` records the velocity profile at
:data:`SAMPLE_TIMES`, :func:`validate` gives the maximum error over u_max at
each of them and at the end, :func:`figures` writes ``profiles.csv`` (y and u
at each sample time, with the series solution) and a plot.  The runnable
script is ``cases/poiseuille.py``.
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
    "NU",
    "SAMPLE_TIMES",
    "U_MAX",
    "F",
    "L",
    "Profiles",
    "figures",
    "make_scene",
    "series",
    "validate",
]

L, NU, F = 1e-3, 1e-6, 2e-4
U_MAX = F * L**2 / (8 * NU)
SAMPLE_TIMES = (0.0225, 0.045, 0.1125, 0.225, 1.0)  # Morris et al. (1997), Fig. 2, plus steady


def series(y: np.ndarray, t: float, terms: int = 200) -> np.ndarray:
    """u(y, t) of start-up Poiseuille flow (the series of ``reference/README.md``).

    Parameters
    ----------
    y : ndarray
        Heights in [0, L].
    t : float
        Time since the start from rest.
    terms : int
        Terms of the series summed.

    Returns
    -------
    ndarray
        The velocity along x at `y`.
    """
    u = F / (2 * NU) * y * (L - y)
    for n in range(terms):
        k = 2 * n + 1
        u -= (4 * F * L**2 / (NU * np.pi**3 * k**3) * np.sin(k * np.pi * y / L)
              * np.exp(-(k**2) * np.pi**2 * NU * t / L**2))  # fmt: skip
    return u


def make_scene(nx: int = 20, t_end: float = 1.0) -> Scene:
    """The channel scene: walls below and above, periodic along x, at rest at t = 0.

    Parameters
    ----------
    nx : int
        Particles across the channel (the periodic length is at least 8 dx).
    t_end : float
        End time in seconds.

    Returns
    -------
    Scene
    """
    dx = L / nx
    width = dx * max(round(0.5 * nx), 8)  # periodic: at least 3 kernel supports
    return Scene(
        name="poiseuille",
        dim=2,
        dx=dx,
        domain=((0.0, 0.0), (width, L)),
        fluid=[FluidBlock((0.0, 0.0), (width, L))],
        walls=("y-", "y+"),
        effects={"viscosity": {"nu": NU}, "gravity": {"g": (F, 0.0)}, "periodic": {"axes": ["x"]}},
        time=TimeSettings(t_end=t_end),
        output=OutputSettings(every=0.05),
    )


class Profiles:
    """Observer: the velocity profile at the sample times (the run stops there)."""

    def __init__(self) -> None:
        self.rows: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        for t in SAMPLE_TIMES:
            if abs(sim.t - t) < 1e-9 * max(1.0, t):
                f = sim.particles.fluid
                self.rows[t] = (sim.particles.x[f, 1].copy(), sim.particles.v[f, 0].copy())


def validate(sim: Simulation, prof: Profiles) -> dict[str, float]:
    """The largest velocity error over u_max at each sampled time and at the end.

    Parameters
    ----------
    sim : Simulation
    prof : Profiles
        The run's observer.

    Returns
    -------
    dict
        ``max_error_over_umax_t<t>`` for each sample, ``max_error_over_umax_final``.
    """
    out = {}
    for t, (y, u) in sorted(prof.rows.items()):
        out[f"max_error_over_umax_t{t:g}"] = float(np.abs(u - series(y, t)).max() / U_MAX)
    f = sim.particles.fluid
    y, u = sim.particles.x[f, 1], sim.particles.v[f, 0]
    out["max_error_over_umax_final"] = float(np.abs(u - series(y, sim.t)).max() / U_MAX)
    return out


def figures(sim: Simulation, out: Path, prof: Profiles) -> None:
    """Write profiles.csv, their plot against the series, the speed field and an
    animation of the frames into `out`."""
    render_field(sim, "speed", out / "field_speed.png")
    run_figures(out, records=sim.records)
    cols: dict[str, np.ndarray] = {}
    computed, series_lines = {}, {}
    yy = np.linspace(0, L, 200)
    for t, (y, u) in sorted(prof.rows.items()):
        o = np.argsort(y)
        cols[f"y_t{t:g}"], cols[f"u_t{t:g}"] = y[o], u[o]
        cols[f"u_series_t{t:g}"] = series(y[o], t)
        computed[f"t = {t:g} s"] = (u[o] * 1e6, y[o] * 1e3)
        # one legend entry for all series lines (matplotlib hides labels starting with "_")
        series_lines["series" if not series_lines else f"_t{t:g}"] = (series(yy, t) * 1e6, yy * 1e3)
    write_csv(out / "profiles.csv", cols)
    plot_comparison(
        out / "profiles.png", computed, series_lines, reference_lines=True, computed_markers=True,
        xlabel="u [um/s]", ylabel="y [mm]", title="start-up Poiseuille flow (dots: isph)", dpi=120,
    )  # fmt: skip
