"""Lid-driven cavity: unit square, lid u = 1 at y = 1, compared with Ghia et al. (1982).

Lagrangian particles with shifting (``frame="eulerian"``: fixed particles with
the convective term, Lind & Stansby 2016).  The centrelines are time-averaged
over a stated window of the settled run (:class:`CenterlineWindow`, sampled
every :data:`SAMPLE_EVERY`) and compared with Ghia's 17 points; the spread of
the instantaneous errors over the window is reported with them
(:func:`validate`).  The interpolation reads every particle, wall particles
carrying their no-slip ghost velocities, so the lid and the walls are seen as
they are.  :func:`figures` writes ``centerline_u.csv`` (y, u along x = 0.5),
``centerline_v.csv`` (x, v along y = 0.5) and a PNG of both against Ghia's
tables.  The runnable script is ``cases/lid_driven_cavity.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...flow.projection import ghost_field
from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...io import write_csv
from ...operators import interpolate
from ..figures import plot_panels, plot_streamlines, render_field, run_figures
from .cavity_reference import GHIA
from .cavity_reference import TABLES as CONVERGED
from .tables import read_table

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = [
    "GHIA",
    "PROFILE_POINTS",
    "SAMPLE_EVERY",
    "CenterlineWindow",
    "converged",
    "figures",
    "ghia",
    "make_scene",
    "probe",
    "validate",
]

SAMPLE_EVERY = 0.25  # simulated time between centreline samples in the averaging window
PROFILE_POINTS = 65


def make_scene(
    nx: int = 50, re: float = 100.0, t_end: float = 15.0, frame: str = "lagrangian"
) -> Scene:
    """The cavity scene: walls on all sides, the top one sliding at u = 1.

    Parameters
    ----------
    nx : int
        Particles across the unit square.
    re : float
        Reynolds number U L / nu (nu = 1 / re).
    t_end : float
        End time.
    frame : {"lagrangian", "eulerian"}
        Moving particles with shifting, or fixed particles with the convective term.

    Returns
    -------
    Scene
    """
    effects = {
        # least squares (exact for quadratics on any particles) rather than the "auto"
        # Morris sum of shifting scenes: Morris's error on the moving particles does not
        # fall with dx (docs/accuracy.md, "The viscous operator")
        "viscosity": {"nu": 1.0 / re, "operator": "consistent"},
        "moving_walls": {"velocity": {"y+": (1.0, 0.0)}},
    }
    if frame == "eulerian":
        effects["eulerian"] = {}
    else:
        # the strongest shifting the step can take at cfl 0.1 (A cfl h^2 at the stability
        # limit 0.78 h^2), the step limited to keep it there at larger cfl (measured:
        # docs/projection.md, "The shifting limit")
        effects["shifting"] = {"A": 8.0, "max_shift": 0.25, "limit": "dt"}
        # the concentration error the shifting leaves, relaxed by moving the particles;
        # tau = 3 against the grid-converged centrelines: u and v x0.6-0.8 of tau 10
        # (chosen against Ghia's table) at nx 25 and 50; tau 1: corner spikes (docs/accuracy.md)
        effects["density_relaxation"] = {"tau": 3.0}
    return Scene(
        name="lid_driven_cavity",
        dim=2,
        dx=1.0 / nx,
        domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        walls=("x-", "x+", "y-", "y+"),
        effects=effects,
        time=TimeSettings(t_end=t_end, cfl=0.1),
        output=OutputSettings(every=0.5),
    )


def ghia(re: float) -> np.ndarray | None:
    """Ghia's table (columns y, u, x, v) for this Reynolds number, if published here.

    Parameters
    ----------
    re : float
        Reynolds number; Ghia's tables shipped here are for 100 and 1000.

    Returns
    -------
    ndarray (17, 4) or None
    """
    return _table(GHIA, re)


def converged(re: float) -> np.ndarray | None:
    """The grid-converged centrelines at Ghia's points (columns y, u, x, v), if shipped.

    Richardson-extrapolated finite differences on 256 and 128 cells
    (:mod:`isph.apps.scenes.cavity_reference`); they agree with Botella & Peyret's
    spectral extrema at Re 1000 to 1e-4 and differ from Ghia's table by RMS
    u 0.0023 / v 0.0047 at Re 100 (Ghia's own grid error, tested).
    """
    return _table(CONVERGED, re)


def _table(names: dict[int, str], re: float) -> np.ndarray | None:
    name = names.get(round(re))
    return read_table(name) if name else None


def probe(
    sim: Simulation, y_for_u: np.ndarray, x_for_v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The centreline velocities of the current state.

    Parameters
    ----------
    sim : Simulation
    y_for_u, x_for_v : ndarray
        Heights at which u is read on x = 0.5, abscissae at which v is read on y = 0.5.

    Returns
    -------
    u, v : ndarray
        Interpolated (quadratic MLS) from every particle, wall particles with
        their ghost velocities.
    """
    ps = sim.particles
    v_all = ghost_field(ps, sim.scene, sim.physics)
    u = interpolate(ps.x, np.c_[np.full(y_for_u.size, 0.5), y_for_u], v_all[:, 0], sim.scene.h)
    v = interpolate(ps.x, np.c_[x_for_v, np.full(x_for_v.size, 0.5)], v_all[:, 1], sim.scene.h)
    return u, v


class CenterlineWindow:
    """Observer: centreline samples every SAMPLE_EVERY from `start` on (at Ghia's
    points and on PROFILE_POINTS-point lines); see :func:`validate`.

    Parameters
    ----------
    re : float
        Reynolds number (chooses Ghia's table).
    start : float
        Start of the averaging window.
    """

    def __init__(self, re: float, start: float) -> None:
        self.ref = ghia(re)
        self.converged = converged(re)
        self.start = start
        self.line = np.linspace(0.0, 1.0, PROFILE_POINTS)
        self.samples: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def times(self, t_end: float) -> list[float]:
        """The sampling times (the run lands on them)."""
        n = int(np.floor((t_end - self.start) / SAMPLE_EVERY + 1e-9))
        return [self.start + k * SAMPLE_EVERY for k in range(max(n, 0) + 1)]

    def take(self, sim: Simulation) -> None:
        """Sample the centrelines of the current state."""
        ys = self.ref[:, 0] if self.ref is not None else np.zeros(0)
        xs = self.ref[:, 2] if self.ref is not None else np.zeros(0)
        u, v = probe(sim, np.r_[ys, self.line], np.r_[xs, self.line])
        k = ys.size
        self.samples.append((sim.t, u[:k], v[:k], u[k:], v[k:]))

    def state(self) -> dict[str, Any]:
        """The samples so far, JSON-able (a checkpoint keeps them, so a resumed run
        averages over its whole window)."""
        return {"samples": [[s[0], *(a.tolist() for a in s[1:])] for s in self.samples]}

    def restore(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state`."""
        self.samples = [
            (float(s[0]), *(np.asarray(a, float) for a in s[1:])) for s in state["samples"]
        ]

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        t = sim.t
        if t >= self.start - 1e-9 and abs(t / SAMPLE_EVERY - round(t / SAMPLE_EVERY)) < 1e-6:
            self.take(sim)

    def mean_profiles(self, sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
        """(y, u) and (x, v) on the lines, averaged over the window (the last state
        if no sample fell in it)."""
        if not self.samples:
            self.take(sim)
        u = np.mean([s[3] for s in self.samples], axis=0)
        v = np.mean([s[4] for s in self.samples], axis=0)
        return np.c_[self.line, u], np.c_[self.line, v]


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def _scores(u: np.ndarray, v: np.ndarray, table: np.ndarray, against: str) -> dict[str, float]:
    """RMS and max errors of the centrelines u, v against a table (columns y, u, x, v)."""
    return {
        f"rms_u_vs_{against}": _rms(u, table[:, 1]),
        f"rms_v_vs_{against}": _rms(v, table[:, 3]),
        f"max_u_vs_{against}": float(np.abs(u - table[:, 1]).max()),
        f"max_v_vs_{against}": float(np.abs(v - table[:, 3]).max()),
    }


def validate(sim: Simulation, window: CenterlineWindow) -> dict[str, Any]:
    """The window-averaged centrelines against Ghia at his 17 points, and against
    the grid-converged solution at the same points (:func:`converged`).

    Parameters
    ----------
    sim : Simulation
    window : CenterlineWindow
        The run's observer (the last state is sampled if it holds no sample).

    Returns
    -------
    dict
        RMS and max errors of u and v, the window, the number of samples and
        the spread (mean and standard deviation) of the instantaneous RMS
        errors; ``rms_u_vs_converged``, ``rms_v_vs_converged`` (and max) against
        the grid-converged solution; empty if there is no table for the Reynolds
        number.
    """
    ref = window.ref
    if ref is None:
        return {}
    if not window.samples:
        window.take(sim)
    u = np.mean([s[1] for s in window.samples], axis=0)
    v = np.mean([s[2] for s in window.samples], axis=0)
    inst_u = [_rms(s[1], ref[:, 1]) for s in window.samples]
    inst_v = [_rms(s[2], ref[:, 3]) for s in window.samples]
    fd = window.converged
    return {
        **_scores(u, v, ref, "ghia"),
        "window": [float(window.samples[0][0]), float(window.samples[-1][0])],
        "samples": len(window.samples),
        "instantaneous_rms_u": [float(np.mean(inst_u)), float(np.std(inst_u))],
        "instantaneous_rms_v": [float(np.mean(inst_v)), float(np.std(inst_v))],
        **(_scores(u, v, fd, "converged") if fd is not None else {}),
    }


def figures(sim: Simulation, out: Path, re: float, window: CenterlineWindow) -> None:
    """Write centerline_u.csv, centerline_v.csv (window averages), their plot
    against Ghia, the speed field, the streamlines and an animation of the frames
    into `out`."""
    render_field(sim, "speed", out / "field_speed.png")
    plot_streamlines(sim, out / "streamlines.png", title=f"Re = {re:g}, t = {sim.t:.3g}")
    run_figures(out, records=sim.records)
    cu, cv = window.mean_profiles(sim)
    write_csv(out / "centerline_u.csv", {"y": cu[:, 0], "u": cu[:, 1]})
    write_csv(out / "centerline_v.csv", {"x": cv[:, 0], "v": cv[:, 1]})
    tables = {"Ghia et al. 1982": window.ref, "grid-converged": window.converged}
    tables = {k: t for k, t in tables.items() if t is not None}
    plot_panels(out / "centerlines.png", [
        {"computed": {"isph": (cu[:, 1], cu[:, 0])},
         "reference": {k: (t[:, 1], t[:, 0]) for k, t in tables.items()} or None,
         "xlabel": "u", "ylabel": "y", "title": f"u on x = 0.5, Re = {re:g}"},
        {"computed": {"isph": (cv[:, 0], cv[:, 1])},
         "reference": {k: (t[:, 2], t[:, 3]) for k, t in tables.items()} or None,
         "xlabel": "x", "ylabel": "v", "title": f"v on y = 0.5, Re = {re:g}"},
    ], dpi=120)  # fmt: skip
