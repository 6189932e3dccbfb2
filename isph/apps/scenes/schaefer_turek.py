"""Flow past a cylinder in a channel: the Schaefer & Turek (1996) benchmarks 2D-1 and 2D-2.

A channel 2.2 long and H = 0.41 high between no-slip walls, a cylinder of diameter
D = 0.1 centred at (0.2, 0.2), the parabolic profile u = 4 U_max y (H - y) / H^2 flowing
in at x = 0 and out at x = 2.2 (:mod:`isph.flow.physics.open_boundaries`), nu = 1e-3,
rho = 1.  With the mean inflow speed U = 2 U_max / 3 the Reynolds number U D / nu is
20 for 2D-1 (U_max = 0.3: a steady flow) and 100 for 2D-2 (U_max = 1.5: periodic
vortex shedding).  The benchmark's quantities:

    C_D = 2 F_x / (rho U^2 D),   C_L = 2 F_y / (rho U^2 D),   dp = p(0.15, 0.2) - p(0.25, 0.2),

F the force the fluid exerts on the cylinder (pressure and viscous parts,
:mod:`isph.flow.forces`), dp the pressure difference between the cylinder's front and
back points; for 2D-2 the maximum C_D and C_L over a period and the Strouhal number
St = D f / U of the lift's frequency f (the spectral peak; the maxima of the forces
averaged over an eighth of a period, the step-to-step force noise taken off).  The
published ranges (Schaefer & Turek, Notes Numer. Fluid Mech. 52 (1996) 547, Tables 3
and 4) are in ``reference/schaefer_turek.csv``.  The runnable script is ``cases/schaefer_turek.py``.
"""

from __future__ import annotations

import csv
import io
from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import InputError
from ...flow.scene import FluidBlock, OutputSettings, Scene, TimeSettings
from ...flow.solids import Solid
from ...operators import interpolate
from ...shapes import Sphere
from .tables import REFERENCE

if TYPE_CHECKING:
    from ...flow.projection import StepRecord
    from ...flow.simulation import Simulation

__all__ = ["BENCHMARKS", "PressureLog", "make_scene", "reference", "validate"]

H, LENGTH, D, CENTRE, NU = 0.41, 2.2, 0.1, (0.2, 0.2), 1e-3
#: U_max and the default end time of each benchmark
BENCHMARKS = {"2D-1": (0.3, 8.0), "2D-2": (1.5, 8.0)}
TABLE = "schaefer_turek.csv"
#: the part of the run the coefficients are averaged (2D-1) or taken over (2D-2)
WINDOW = 0.25


def mean_speed(benchmark: str) -> float:
    """U = 2 U_max / 3, the mean of the inflow profile."""
    return 2.0 * BENCHMARKS[benchmark][0] / 3.0


def reference(benchmark: str) -> dict[str, tuple[float, float]]:
    """The published (lower, upper) bounds of each quantity of `benchmark`."""
    source = REFERENCE / TABLE
    if not source.is_file():
        raise FileNotFoundError(f"the reference table {TABLE} is not installed")
    number = {"2D-1": "1", "2D-2": "2"}[benchmark]
    rows = csv.DictReader(io.StringIO(source.read_text()))
    return {r["quantity"]: (float(r["lower"]), float(r["upper"]))
            for r in rows if r["benchmark"] == number}  # fmt: skip


def make_scene(res: int = 20, benchmark: str = "2D-1", t_end: float | None = None) -> Scene:
    """The channel with its cylinder, `res` particles across D, to `t_end` (default the
    benchmark's), started from the inflow profile everywhere."""
    if benchmark not in BENCHMARKS:
        raise InputError(f"benchmark {benchmark!r} is not one of {sorted(BENCHMARKS)}")
    u_max, default_end = BENCHMARKS[benchmark]
    dx = D / res

    def inflow(x: np.ndarray, t: float) -> np.ndarray:
        out = np.zeros_like(x)
        out[:, 0] = 4.0 * u_max * x[:, 1] * (H - x[:, 1]) / H**2
        return out

    end = default_end if t_end is None else t_end
    return Scene(
        name="schaefer_turek",
        dim=2,
        dx=dx,
        domain=((0.0, 0.0), (LENGTH, H)),
        fluid=[FluidBlock((0.0, 0.0), (LENGTH, H))],
        walls=("y-", "y+"),
        solids=[Solid(Sphere(CENTRE, D / 2), name="cylinder")],
        effects={
            "viscosity": {"nu": NU},
            "shifting": {},
            "open_boundaries": {
                "inflow": {"side": "x-", "velocity": inflow},
                "outflow": {"side": "x+"},
            },
        },
        initial_velocity=lambda x: inflow(x, 0.0),
        time=TimeSettings(t_end=end),
        output=OutputSettings(every=end / 8),
    )


class PressureLog:
    """Observer: the pressure difference across the cylinder, every `every` (s)."""

    def __init__(self, every: float = 0.05) -> None:
        self.every, self.next = every, 0.0
        self.t: list[float] = []
        self.dp: list[float] = []

    def __call__(self, sim: Simulation, record: StepRecord) -> None:
        if sim.t + 1e-12 < self.next:
            return
        self.next = sim.t + self.every
        self.t.append(sim.t)
        self.dp.append(pressure_difference(sim))


def pressure_difference(sim: Simulation) -> float:
    """p(0.15, 0.2) - p(0.25, 0.2), interpolated (quadratic MLS) from the fluid and the
    cylinder's wall particles (their pressure is the fluid's, extrapolated)."""
    ps = sim.particles
    near = np.hypot(ps.x[:, 0] - CENTRE[0], ps.x[:, 1] - CENTRE[1]) < D
    points = np.array([[CENTRE[0] - D / 2, CENTRE[1]], [CENTRE[0] + D / 2, CENTRE[1]]])
    front, back = interpolate(ps.x[near], points, ps.p[near], sim.scene.h)
    return float(front - back)


def coefficients(sim: Simulation, benchmark: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, C_D, C_L) of every step from its records."""
    U = mean_speed(benchmark)
    scale = 0.5 * sim.scene.rho0 * U**2 * D
    t = np.array([r.t for r in sim.records])
    fx = np.array([r.forces["cylinder.pressure.x"] + r.forces["cylinder.viscous.x"]
                   for r in sim.records])  # fmt: skip
    fy = np.array([r.forces["cylinder.pressure.y"] + r.forces["cylinder.viscous.y"]
                   for r in sim.records])  # fmt: skip
    return t, fx / scale, fy / scale


def validate(sim: Simulation, log: PressureLog, benchmark: str) -> dict[str, Any]:
    """The benchmark's quantities over the last quarter of the run against the published
    ranges: 2D-1 the means of C_D, C_L and dp (and their spread over the window);
    2D-2 the maxima of C_D and C_L averaged over an eighth of the shedding period
    (:func:`smoothed`; the raw maxima beside) and St from the lift's spectral peak."""
    t, cd, cl = coefficients(sim, benchmark)
    late = t >= t[-1] * (1.0 - WINDOW)
    dp_t, dp = np.array(log.t), np.array(log.dp)
    dp_late = dp[dp_t >= t[-1] * (1.0 - WINDOW)] if dp.size else np.array([np.nan])
    ref = reference(benchmark)
    out: dict[str, Any] = {"benchmark": benchmark, "window": [float(t[late][0]), float(t[-1])]}
    if benchmark == "2D-1":
        values = {"cd": cd[late].mean(), "cl": cl[late].mean(), "dp": dp_late.mean()}
        out["spread"] = {"cd": float(cd[late].std()), "cl": float(cl[late].std()),
                         "dp": float(dp_late.std())}  # fmt: skip
    else:
        f = strouhal(t[late], cl[late])
        window = 1.0 / (SMOOTHING * f) if np.isfinite(f) and f > 0 else 0.0
        values = {"cd_max": smoothed(t, cd, window)[late].max(),
                  "cl_max": smoothed(t, cl, window)[late].max(),
                  "st": f * D / mean_speed(benchmark)}  # fmt: skip
        out["raw_max"] = {"cd": float(cd[late].max()), "cl": float(cl[late].max())}
        out["smoothing"] = window
    for name, value in values.items():
        lo, hi = ref[name]
        mid = 0.5 * (lo + hi)
        out[name] = float(value)
        out[f"{name}_reference"] = [lo, hi]
        out[f"{name}_error"] = float(value / mid - 1.0)
    return out


def strouhal(t: np.ndarray, signal: np.ndarray) -> float:
    """The dominant frequency of `signal` (nan for fewer than 16 samples): the peak of
    the periodogram of its fluctuation, resampled on a uniform grid and Hann-windowed.
    Robust to the step-to-step force noise, whose zero crossings a period count would
    take for the shedding's (at D / dx = 10 they made St 1.11 instead of 0.300)."""
    if t.size < 16 or t[-1] <= t[0]:
        return float("nan")
    grid = np.linspace(t[0], t[-1], max(1024, 2 * t.size))
    y = np.interp(grid, t, signal)
    y = (y - y.mean()) * np.hanning(y.size)
    power = np.abs(np.fft.rfft(y)) ** 2
    freq = np.fft.rfftfreq(y.size, grid[1] - grid[0])
    return float(freq[1 + np.argmax(power[1:])])


#: the maxima of 2D-2 are of the forces averaged over 1 / SMOOTHING of the period
SMOOTHING = 8


def smoothed(t: np.ndarray, signal: np.ndarray, window: float) -> np.ndarray:
    """`signal` averaged over `window` (s) centred on every sample (itself when the
    window holds one sample): the shedding's maxima without the step-to-step noise."""
    if window <= 0:
        return signal
    cum = np.concatenate([[0.0], np.cumsum(signal)])
    lo = np.searchsorted(t, t - window / 2, side="left")
    hi = np.searchsorted(t, t + window / 2, side="right")
    return (cum[hi] - cum[lo]) / np.maximum(hi - lo, 1)
