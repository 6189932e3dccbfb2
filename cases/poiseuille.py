"""Start-up plane Poiseuille flow (Morris, Fox & Zhu 1997) against the series solution.

Water between walls y = 0 and y = L = 1 mm, driven by a body force
F = 2e-4 m/s^2 (nu = 1e-6 m^2/s, u_max = F L^2 / (8 nu) = 2.5e-5 m/s),
periodic along x.  Writes ``profiles.csv`` (y and u at each sample time, with
the series solution), a plot and ``summary.json`` with the maximum error over
u_max at each time and at steady state.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from isph.case import case_arguments, run_case
from isph.figures import plot_comparison, render_field, run_figures
from isph.io import write_csv
from isph.scene import FluidBlock, OutputSettings, Scene, TimeSettings

L, NU, F = 1e-3, 1e-6, 2e-4
U_MAX = F * L**2 / (8 * NU)
SAMPLE_TIMES = (0.0225, 0.045, 0.1125, 0.225, 1.0)  # Morris et al. (1997), Fig. 2, plus steady


def series(y: np.ndarray, t: float, terms: int = 200) -> np.ndarray:
    """u(y, t) of start-up Poiseuille flow (the README's formula)."""
    u = F / (2 * NU) * y * (L - y)
    for n in range(terms):
        k = 2 * n + 1
        u -= (4 * F * L**2 / (NU * np.pi**3 * k**3) * np.sin(k * np.pi * y / L)
              * np.exp(-(k**2) * np.pi**2 * NU * t / L**2))  # fmt: skip
    return u


def make_scene(nx: int = 20, t_end: float = 1.0) -> Scene:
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

    def __call__(self, sim, record) -> None:
        for t in SAMPLE_TIMES:
            if abs(sim.t - t) < 1e-9 * max(1.0, t):
                f = sim.particles.fluid
                self.rows[t] = (sim.particles.x[f, 1].copy(), sim.particles.v[f, 0].copy())


def validate(sim, prof: Profiles) -> dict:
    out = {}
    for t, (y, u) in sorted(prof.rows.items()):
        out[f"max_error_over_umax_t{t:g}"] = float(np.abs(u - series(y, t)).max() / U_MAX)
    f = sim.particles.fluid
    y, u = sim.particles.x[f, 1], sim.particles.v[f, 0]
    out["max_error_over_umax_final"] = float(np.abs(u - series(y, sim.t)).max() / U_MAX)
    return out


def figures(sim, out: Path, prof: Profiles) -> None:
    render_field(sim, "speed", out / "field_speed.png")
    run_figures(out)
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


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 20, "t_end": 1.0, "case": "poiseuille"})
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.t_end or 1.0)
    prof = Profiles()
    return run_case(scene, args, validate=lambda sim: validate(sim, prof),
                    figures=lambda sim, out: figures(sim, out, prof), observers=[prof],
                    stops=SAMPLE_TIMES)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
