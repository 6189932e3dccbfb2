"""A tank at rest under gravity: pressure against rho g (H - y), particles at rest.

Water column H = 1 m in a tank 1 m wide (walls left, right, bottom; free
surface on top), g = 9.81.  Writes ``pressure.csv`` (y, p, p_exact), a plot
and ``summary.json`` with the largest pressure error over rho g H below
0.9 H and the largest speed over sqrt(g H) during the run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from isph.case import case_arguments, run_case
from isph.figures import plot_comparison, render_field, run_figures
from isph.io import write_csv
from isph.scene import FluidBlock, OutputSettings, Scene, TimeSettings

G, H, WIDTH, RHO = 9.81, 1.0, 1.0, 1000.0


def make_scene(nx: int = 20, t_end: float = 10.0, dim: int = 2) -> Scene:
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

    def __call__(self, sim, record) -> None:
        f = sim.particles.fluid
        self.value = max(self.value, float(np.linalg.norm(sim.particles.v[f], axis=1).max()))


def validate(sim, speed: MaxSpeed) -> dict:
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


def figures(sim, out: Path) -> None:
    render_field(sim, "pressure", out / "field_pressure.png")
    run_figures(out, "pressure")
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


def main(argv: list[str] | None = None, dim: int = 2) -> dict:
    name = "hydrostatic" if dim == 2 else "hydrostatic_3d"
    defaults = {"nx": 20 if dim == 2 else 8, "t_end": 10.0 if dim == 2 else 2.0, "case": name}
    args = case_arguments(__doc__.splitlines()[0], defaults).parse_args(argv)
    scene = make_scene(args.nx, args.t_end or defaults["t_end"], dim)
    speed = MaxSpeed()
    return run_case(scene, args, validate=lambda sim: validate(sim, speed),
                    figures=figures, observers=[speed])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
