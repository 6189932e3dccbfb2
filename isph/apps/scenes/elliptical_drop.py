"""Elliptical drop: a circular drop stretched by its own initial velocity (Monaghan 1994).

A circle of radius R = 1 of inviscid fluid, no gravity, no walls, a free surface all
round, starts with the linear velocity u = A0 (-x, y), A0 = 100 1/s: the classical
free-surface test of SPH (Monaghan, J. Comput. Phys. 110 (1994) 399-406; PySPH's
``elliptical_drop`` example).  The flow stays linear, u = A(t) (-x, y), and the drop
an ellipse of semi-axes a(t) (along x) and b = R^2 / a (volume kept) with the
pressure p = P(t) (1 - x^2 / a^2 - y^2 / b^2), p = 0 on the surface.  The momentum
equation gives, with R = 1 (derived in ``docs/simulator.md``):

    dA/dt = A^2 (a^4 - 1) / (a^4 + 1),    da/dt = -A a,    P = rho a^2 (A^2 - dA/dt) / 2,

and the kinetic energy rho pi A^2 (a^2 + b^2) / 8 stays what it was.  The drop is one
of :mod:`isph.shapes`' disks (the scene has no box of fluid).  :func:`validate`
measures the semi-axes from the second moments of the particles (a uniform ellipse
has <x^2> = a^2 / 4: the ratio to the start's moments takes out the lattice's own
offset), the centre pressure and the kinetic energy.  The runnable script is
``cases/elliptical_drop.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.integrate import solve_ivp

from ...flow.build import fluid_points
from ...flow.scene import OutputSettings, Scene, TimeSettings
from ...io import write_csv
from ...shapes import Sphere
from ..figures import plot_comparison, run_figures

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = ["A0", "RHO", "T_END", "DropLog", "exact", "figures", "make_scene", "validate"]

A0, RHO, RADIUS = 100.0, 1000.0, 1.0
T_END = 0.0076  # Monaghan's and PySPH's end time: b grows to 1.94 R


def exact(t: np.ndarray) -> dict[str, np.ndarray]:
    """The exact a(t), b(t), A(t) and centre pressure P(t) (the ODEs of the module
    docstring, integrated to 1e-12)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))

    def rhs(_, y):
        return [y[0] ** 2 * (y[1] ** 4 - 1) / (y[1] ** 4 + 1), -y[0] * y[1]]

    sol = solve_ivp(rhs, (0.0, max(float(t.max()), 1e-12)), [A0, RADIUS], rtol=1e-12,
                    atol=1e-12, dense_output=True)  # fmt: skip
    big_a, a = sol.sol(t)
    dadt = big_a**2 * (a**4 - 1) / (a**4 + 1)
    return {"a": a, "b": RADIUS**2 / a, "A": big_a, "P": RHO * a**2 * (big_a**2 - dadt) / 2}


def _velocity(x: np.ndarray) -> np.ndarray:
    return A0 * np.stack([-x[:, 0], x[:, 1]], axis=1)


def _pressure(x: np.ndarray) -> np.ndarray:
    return float(exact(0.0)["P"][0]) * (1.0 - (x**2).sum(axis=1) / RADIUS**2)


def make_scene(nx: int = 40, t_end: float = T_END) -> Scene:
    """The drop scene (2D).

    Parameters
    ----------
    nx : int
        Particles across the diameter 2R.
    t_end : float
        End time in seconds (Monaghan's 0.0076 by default).

    Returns
    -------
    Scene
        Named ``elliptical_drop``.
    """
    return Scene(
        name="elliptical_drop",
        dim=2,
        dx=2 * RADIUS / nx,
        rho0=RHO,
        domain=((-1.5 * RADIUS, -2.5 * RADIUS), (1.5 * RADIUS, 2.5 * RADIUS)),
        fluid=[Sphere((0.0, 0.0), RADIUS)],
        effects={"free_surface": {}},
        time=TimeSettings(t_end=t_end),
        output=OutputSettings(every=t_end / 8),
        initial_velocity=_velocity,
        initial_pressure=_pressure,
    )


class DropLog:
    """Observer: the semi-axes (from the second moments), the centre pressure and the
    kinetic energy after every step."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.a: list[float] = []
        self.b: list[float] = []
        self.p_centre: list[float] = []
        self.kinetic: list[float] = []
        self._moments: np.ndarray | None = None

    def _start(self, sim: Simulation) -> None:
        """The state at t = 0: the lattice disk (rebuilt: the observer first runs
        after the first step), its initial velocity and pressure."""
        x = fluid_points(sim.scene)
        self._moments = (x**2).mean(axis=0)  # the disk is centred on the origin
        m = sim.scene.rho0 * sim.scene.dx**2
        near = np.linalg.norm(x, axis=1) < 1.5 * sim.scene.dx
        self._append(0.0, RADIUS, RADIUS, float(_pressure(x[near]).mean()),
                     float(0.5 * m * (_velocity(x) ** 2).sum()))  # fmt: skip

    def _append(self, t: float, a: float, b: float, p: float, kinetic: float) -> None:
        self.t.append(t)
        self.a.append(a)
        self.b.append(b)
        self.p_centre.append(p)
        self.kinetic.append(kinetic)

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        if self._moments is None:
            self._start(sim)
        ps = sim.particles
        f = ps.fluid
        x, m = ps.x[f], ps.m[f]
        centre = np.average(x, axis=0, weights=m)
        moments = np.average((x - centre) ** 2, axis=0, weights=m)
        a, b = RADIUS * np.sqrt(moments / self._moments)
        near = np.linalg.norm(x - centre, axis=1) < 1.5 * sim.scene.dx
        self._append(sim.t, float(a), float(b), float(ps.p[f][near].mean()),
                     float(0.5 * (m * (ps.v[f] ** 2).sum(axis=1)).sum()))  # fmt: skip


def validate(sim: Simulation, log: DropLog) -> dict[str, Any]:
    """The semi-axes, the centre pressure and the kinetic energy against the exact drop.

    Returns
    -------
    dict
        ``a``, ``b`` at the end and their exact values, ``b_error`` (relative),
        ``axes_error`` (the largest relative error of a and b over the run),
        ``pressure_error`` (the centre pressure at the end, relative to P),
        ``kinetic_change`` (the largest |KE / KE0 - 1| over the run).
    """
    if len(log.t) < 2:
        return {}
    t = np.asarray(log.t)
    ref = exact(t)
    a, b = np.asarray(log.a), np.asarray(log.b)
    ke = np.asarray(log.kinetic)
    axes = np.maximum(np.abs(a / ref["a"] - 1), np.abs(b / ref["b"] - 1))
    return {
        "t": float(t[-1]),
        "a": float(a[-1]),
        "a_exact": float(ref["a"][-1]),
        "b": float(b[-1]),
        "b_exact": float(ref["b"][-1]),
        "b_error": float(b[-1] / ref["b"][-1] - 1.0),
        "axes_error": float(axes[1:].max()),
        "pressure_error": float(log.p_centre[-1] / ref["P"][-1] - 1.0),
        "kinetic_change": float(np.abs(ke[1:] / ke[0] - 1.0).max()),
    }


def figures(sim: Simulation, out: Path, log: DropLog) -> None:
    """drop.csv (t, a, b, centre pressure, kinetic energy), the semi-axes against the
    exact drop, the frames."""
    run_figures(out, strip=4, time_label=lambda t: f"t = {1e3 * t:.2f} ms", records=sim.records)
    t = np.asarray(log.t)
    write_csv(out / "drop.csv", {"t": t, "a": np.asarray(log.a), "b": np.asarray(log.b),
                                 "p_centre": np.asarray(log.p_centre),
                                 "kinetic": np.asarray(log.kinetic)})  # fmt: skip
    fine = np.linspace(0.0, t[-1] if t.size else T_END, 200)
    ref = exact(fine)
    plot_comparison(
        out / "drop.png", {"isph a": (1e3 * t, np.asarray(log.a)),
                           "isph b": (1e3 * t, np.asarray(log.b))},
        {"exact a": (1e3 * fine, ref["a"]), "exact b": (1e3 * fine, ref["b"])},
        xlabel="t (ms)", ylabel="semi-axis / R", title="elliptical drop", dpi=120,
    )  # fmt: skip
