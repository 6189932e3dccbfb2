"""Standing wave: one wavelength of a small cosine wave sloshing in a tank 2H wide.

A tank of depth H and width 2H; the surface starts at rest as
eta = a cos(k x), k = pi / H (one wavelength 2H), a = 0.01 H; free-slip walls on the
sides and the floor, gravity, a free surface.  Linear theory (Lamb 1932, Hydrodynamics, §227):

    eta(x, t) = a cos(k x) cos(omega t),    omega^2 = g k tanh(k H),

and the wave's energy (per unit width, over the wavelength) E_w = rho g a^2 (2H) / 4.
A viscous wave decays as a e^{-gamma t}; :func:`viscous_decay` gives gamma: 2 nu k^2
from the interior, Lamb §348, at any depth; the potential flow has no shear stress on
the free-slip walls (phi_xy = 0 at x = 0, 2H and at y = 0), so they add nothing; with
no-slip walls their Stokes layers would.

The fluid starts displaced by the linear wave's own displacement field (divergence
free, so the particles keep their volume), xi = (a / sinh kH) (-sin kx cosh ky,
cos kx sinh ky), with the pressure of that instant, p = rho g (H - y + a cos kx
cosh ky / cosh kH).  :class:`WaveLog` records the amplitude, the first cosine mode of
the columns' top particles, and the change of the fluid's mechanical energy since
the start, which :func:`validate` gives in units of the wave's energy E_w (a
fraction of the whole, a^2 / (2 H^2) = 5e-5: E - E0 is what the books measure to
round-off, while the wave's own potential, second order in a, is not separable
from the lattice's); it fits the period and the decay and compares them with
theory.  The runnable script is ``cases/standing_wave.py``.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...flow.build import fluid_points
from ...flow.gauges import surface_elevation
from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...io import write_csv
from ..figures import plot_comparison, run_figures

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = [
    "AMPLITUDE",
    "OMEGA",
    "PERIOD",
    "RHO",
    "G",
    "H",
    "K",
    "WaveLog",
    "figures",
    "fit_wave",
    "make_scene",
    "split_drift",
    "surface_mode",
    "validate",
    "viscous_decay",
    "wave_energy",
]

H, G, RHO = 1.0, 9.81, 1000.0
K = np.pi / H  # one wavelength across the tank's 2H
AMPLITUDE = 0.01 * H
OMEGA = float(np.sqrt(G * K * np.tanh(K * H)))
PERIOD = 2 * np.pi / OMEGA


def viscous_decay(nu: float, walls: str = "free_slip") -> float:
    """The linear decay rate gamma of the standing wave's amplitude (1/s), with
    free-slip (the scene's) or no-slip `walls`.

    gamma = D / (2 E_w), the mean dissipation D over the wave's energy
    E_w = rho g a^2 L / 4 (L = 2H).  With the potential phi = A cos kx cosh ky,
    A = a omega / (k sinh kH):

    * the interior, D = 2 mu int e_ij e_ij: gamma = 2 nu k^2 at any depth (Lamb 1932,
      §348);
    * the Stokes layers, each dissipating rho U^2 sqrt(nu omega / 2) / 2 per unit area
      under a tangential velocity U cos(omega t) (Lamb §347): on the floor
      (U = A k sin kx) gamma = s k / sinh 2kH, on the two side walls
      (U = A k sinh ky) gamma = (s / L) (1 - 2kH / sinh 2kH), s = sqrt(nu omega / 2)
      (the bottom's share as Lamb §349 gives it for a progressive wave).

    On free-slip walls the potential flow's shear stress vanishes (phi_xy = 0 on
    x = 0, 2H and y = 0) and there is no layer.  At kH = pi and sqrt(g H) H / nu = 1000:
    0.0618 (interior) + 0.0011 (floor) + 0.0455 (walls, no-slip) = 0.108 / s.  The free
    surface's own layer and the contact lines are left out (a clean surface: higher
    order in nu).
    """
    kh = K * H
    interior = 2.0 * nu * K**2
    if walls == "free_slip":
        return float(interior)
    s = np.sqrt(nu * OMEGA / 2.0)
    floor = K * s / np.sinh(2 * kh)
    layers = s / (2.0 * H) * (1.0 - 2 * kh / np.sinh(2 * kh))
    return float(interior + floor + layers)


def _displacement(x: np.ndarray) -> np.ndarray:
    """The linear wave's displacement at maximum elevation (zero at the walls' normal
    directions and the floor)."""
    kx, ky = K * x[:, 0], K * x[:, 1]
    scale = AMPLITUDE / np.sinh(K * H)
    return scale * np.column_stack([-np.sin(kx) * np.cosh(ky), np.cos(kx) * np.sinh(ky)])


def displaced(x: np.ndarray) -> np.ndarray:
    """The flat lattice moved to the wave's start."""
    return x + _displacement(x)


def wave_pressure(x: np.ndarray) -> np.ndarray:
    """The linear pressure at maximum elevation (the fluid at rest, accelerating)."""
    dynamic = AMPLITUDE * np.cos(K * x[:, 0]) * np.cosh(K * x[:, 1]) / np.cosh(K * H)
    return RHO * G * (H - x[:, 1] + dynamic)


def make_scene(nx: int = 40, periods: float = 10.0, nu: float = 0.0) -> Scene:
    """The standing-wave scene (2D).

    Parameters
    ----------
    nx : int
        Particles over the depth H (2 nx across the tank).
    periods : float
        End time in linear periods.
    nu : float
        Kinematic viscosity (0: inviscid, no viscosity term; the Reynolds number
        sqrt(g H) H / nu = 1000 at nu = 3.13e-3).

    Returns
    -------
    Scene
        Named ``standing_wave``.
    """
    effects: dict[str, dict[str, Any]] = {
        "gravity": {"g": (0.0, -G)},
        "free_surface": {},
        "shifting": {},
    }
    if nu > 0:
        effects["viscosity"] = {"nu": nu}
    return Scene(
        name="standing_wave",
        dim=2,
        dx=H / nx,
        rho0=RHO,
        domain=((0.0, 0.0), (2 * H, 1.5 * H)),
        fluid=[FluidBlock((0.0, 0.0), (2 * H, H))],
        walls=("x-", "x+", "y-"),
        free_slip=("x-", "x+", "y-"),
        effects=effects,
        time=TimeSettings(t_end=periods * PERIOD),
        output=OutputSettings(every=0.25 * PERIOD),
        initial_position=displaced,
        initial_pressure=wave_pressure,
    )


class WaveLog:
    """Observer: the wave's amplitude and energy after every step.

    The amplitude is the cos(k x) mode of the surface elevation read by wave
    gauges (:func:`surface_mode`); the first entry is the start's reading, the
    reference of ``amplitude_end``; the energy is E - E0, E = K + P of the fluid
    from the step's books.
    """

    def __init__(self) -> None:
        self.t: list[float] = []
        self.amplitude: list[float] = []
        self.energy: list[float] = []
        self.start: float | None = None

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        sc, ps = sim.scene, sim.particles
        if self.start is None:  # the start's reading: the scene's displaced lattice
            self.start = record.energy["start"]
            self.t.append(record.t - record.dt)
            x0 = sc.initial_position(fluid_points(sc))
            self.amplitude.append(surface_mode(x0, sc.dx, sc.dx**2, sc.h, sc.kernel))
            self.energy.append(0.0)
        self.t.append(sim.t)
        f = ps.fluid
        self.amplitude.append(surface_mode(ps.x[f], sc.dx, ps.volume[f], sc.h, sc.kernel))
        self.energy.append(record.energy["end"] - self.start)


def wave_energy() -> float:
    """E_w = rho g a^2 L / 4 (per unit width, L = 2H): the linear wave's energy."""
    return RHO * G * AMPLITUDE**2 * (2 * H) / 4


def surface_mode(
    x: np.ndarray, dx: float, volume: float | np.ndarray | None = None,
    h: float | None = None, kernel: str = "quartic",
) -> float:  # fmt: skip
    """A of c + A cos(k x) fitted to the surface elevation at one wave gauge per
    spacing (:func:`isph.flow.gauges.surface_elevation`, C = C_lattice / 2), from
    3 dx off each wall (where the kernel's support stays inside the fluid).

    The gauges read a continuous function of the positions.  The highest particle of
    each dx-wide column (the first reading) jumped by one spacing whenever a surface
    particle drifted into the next column: at nx 20 it made the wave look 50-90 %
    higher after 4 periods, while the surface particles' own cosine mode stayed
    within 0.95-0.99 of the start (docs/simulator.md).
    """
    v = dx * dx if volume is None else volume
    gauges = np.arange(3 * dx, 2 * H - 3 * dx + 0.5 * dx, dx)
    eta = surface_elevation(x, v, gauges, 1.3 * dx if h is None else h, dx, kernel)
    wet = np.isfinite(eta)
    basis = np.column_stack([np.ones(wet.sum()), np.cos(K * gauges[wet])])
    coef, *_ = np.linalg.lstsq(basis, eta[wet], rcond=None)
    return float(coef[1])


def fit_wave(t: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """(period, decay rate gamma) of a(t) ~ A e^{-gamma t} cos(omega t + phi): the
    period from the mean spacing of the zero crossings (interpolated), gamma from a
    line through log |a| at the extrema of each half period."""
    s = np.sign(a)
    k = np.flatnonzero(s[:-1] * s[1:] < 0)
    if k.size < 3:
        return float("nan"), float("nan")
    zeros = t[k] - a[k] * (t[k + 1] - t[k]) / (a[k + 1] - a[k])
    period = 2.0 * float(np.mean(np.diff(zeros)))
    peaks_t, peaks_a = [], []
    for lo, hi in itertools.pairwise(zeros):
        inside = (t > lo) & (t < hi)
        if inside.any():
            j = np.flatnonzero(inside)[np.argmax(np.abs(a[inside]))]
            peaks_t.append(t[j])
            peaks_a.append(abs(a[j]))
    if len(peaks_t) < 2:
        return period, float("nan")
    slope = np.polyfit(peaks_t, np.log(peaks_a), 1)[0]
    return period, float(-slope)


def split_drift(t: np.ndarray, a: np.ndarray, period: float) -> tuple[np.ndarray, ...]:
    """(t', oscillation, drift) of a(t) resampled on a uniform grid t': the drift is
    the mean of a over one period centred on each time (held at its first and last
    values within half a period of the ends), the oscillation what is left.

    A standing wave's amplitude is its oscillation; a slow change of the same mode
    (the surface settling into a static shape) is the drift, reported apart."""
    tt = np.linspace(t[0], t[-1], max(2000, 200 * int(np.ceil((t[-1] - t[0]) / period))))
    aa = np.interp(tt, t, a)
    w = max(1, round(period / (tt[1] - tt[0])))
    if w >= tt.size:
        return tt, aa - aa.mean(), np.full_like(aa, aa.mean())
    c = np.concatenate([[0.0], np.cumsum(aa)])
    drift = np.interp(tt, tt[: tt.size - w + 1] + 0.5 * (tt[w - 1] - tt[0]),
                      (c[w:] - c[:-w]) / w)  # fmt: skip
    return tt, aa - drift, drift


def validate(sim: Simulation, log: WaveLog) -> dict[str, Any]:
    """The period, the decay and the energy against linear theory (period and decay
    fitted to the oscillation, the drift taken off).

    Returns
    -------
    dict
        ``period``, ``period_theory``, ``period_error`` (relative); ``decay_rate``
        (1/s, fitted), ``decay_theory`` (:func:`viscous_decay`, 0 inviscid);
        ``amplitude_end`` (half the oscillation's range over the last period, over
        the start's reading) and ``drift_end`` (the mode's slow part at the end,
        the same units; :func:`split_drift`);
        ``energy_change`` and ``energy_max_rise``: E - E0 at the end and at its
        highest, over the wave's energy :func:`wave_energy`.
    """
    t, a = np.asarray(log.t), np.asarray(log.amplitude)
    if t.size < 3:
        return {}
    tt, osc, drift = split_drift(t, a, PERIOD)
    period, gamma = fit_wave(tt, osc)
    if np.isfinite(period):  # again over the measured period: the mean of one whole cycle
        tt, osc, drift = split_drift(t, a, period)
        period, gamma = fit_wave(tt, osc)
    last = tt >= tt[-1] - PERIOD
    nu = sim.physics.viscosity
    e = np.asarray(log.energy)
    return {
        "period": period,
        "period_theory": PERIOD,
        "period_error": period / PERIOD - 1.0,
        "decay_rate": gamma,
        "decay_theory": viscous_decay(nu) if nu > 0 else 0.0,
        "amplitude_end": float(0.5 * np.ptp(osc[last]) / a[0]),
        "drift_end": float(drift[-1] / a[0]),
        "energy_change": float(e[-1] / wave_energy()),
        "energy_max_rise": float(e.max() / wave_energy()),
    }


def figures(sim: Simulation, out: Path, log: WaveLog) -> None:
    """wave.csv (t, amplitude, E - E0), its plot against linear theory, the
    frames and the energy books."""
    run_figures(out, strip=4, time_label=lambda t: f"t / T = {t / PERIOD:.2f}",
                records=sim.records)  # fmt: skip
    t, a = np.asarray(log.t), np.asarray(log.amplitude)
    write_csv(out / "wave.csv", {"t": t, "amplitude": a, "energy_change": np.asarray(log.energy)})
    nu = sim.physics.viscosity
    gamma = viscous_decay(nu) if nu > 0 else 0.0
    fine = np.linspace(0.0, t[-1] if t.size else PERIOD, 400)
    plot_comparison(
        out / "wave.png", {"isph": (t / PERIOD, a / a[0])},
        {"linear theory": (fine / PERIOD, np.exp(-gamma * fine) * np.cos(OMEGA * fine))},
        xlabel="t / T", ylabel="a / a0", title="standing wave: amplitude", dpi=120,
    )  # fmt: skip
