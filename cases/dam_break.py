"""Dam break: a water column L wide and 2L high collapsing in a tank 4L wide.

Surge-front position Z = z/L against T = t sqrt(2 g / L), compared with the
experiment of Koshizuka & Oka (1996) (cases/reference/dambreak_front.csv) up
to the impact on the far wall.  Free surface, gravity, walls, shifting; the
column starts at rest in hydrostatic equilibrium.  ``--nx`` sets the particles
across the initial column width; the default run covers T up to 8 (the impact,
the run-up and the plunging wave).  In 3D (``cases/dam_break_3d.py``) the
column spans the tank's width, WIDTH_3D.  Writes ``front.csv`` (T, Z), a plot,
frames and ``summary.json`` with the front errors (absolute and relative RMS)
and whether every particle stayed in the tank.  The front is the largest x of
the fluid particles that belong to the main body (at least 8 neighbours), so a
detached droplet does not count.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from isph.case import case_arguments, run_case
from isph.figures import plot_comparison, render_field, run_figures
from isph.io import write_csv
from isph.neighbours import find_neighbours
from isph.scene import FluidBlock, OutputSettings, Scene, TimeSettings

L, G, RHO = 1.0, 9.81, 1000.0
T_SCALE = np.sqrt(L / (2 * G))  # t = T * T_SCALE
T_IMPACT = 3.1  # the last reference point before the surge meets the far wall (T = 3.096)
WIDTH_3D = 0.5 * L
REFERENCE = Path(__file__).resolve().parent / "reference" / "dambreak_front.csv"


def make_scene(nx: int = 20, t_end_T: float = 8.0, dim: int = 2) -> Scene:
    across = () if dim == 2 else (WIDTH_3D,)
    walls = ("x-", "x+", "y-") if dim == 2 else ("x-", "x+", "y-", "y+", "z-")
    return Scene(
        name="dam_break" if dim == 2 else "dam_break_3d",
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


def front(sim) -> float:
    ps = sim.particles
    f = np.flatnonzero(ps.fluid)
    nl = find_neighbours(ps.x[f], sim.scene.h, support=2.0)
    body = nl.counts() >= 8
    return float(ps.x[f[body], 0].max() / L) if body.any() else float("nan")


class FrontLog:
    """Observer: the front every 0.05 T, and the fluid particles ever found outside
    the tank (beyond a wall face)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, float]] = []
        self.next = 0.0
        self.escaped = 0

    def __call__(self, sim, record) -> None:
        T = sim.t / T_SCALE
        ps, scene = sim.particles, sim.scene
        x = ps.x[ps.fluid]
        outside = (x[:, 0] < 0) | (x[:, 0] > 4 * L) | (x[:, -1] < 0)
        if scene.dim == 3:
            outside |= (x[:, 1] < 0) | (x[:, 1] > WIDTH_3D)
        self.escaped = max(self.escaped, int(outside.sum()))
        if T >= self.next - 1e-9:
            self.rows.append((T, front(sim)))
            self.next += 0.05


def reference() -> np.ndarray | None:
    if not REFERENCE.exists():
        return None
    return np.loadtxt(REFERENCE, delimiter=",", skiprows=1, usecols=(1, 2))


def validate(sim, log: FrontLog) -> dict:
    """Front errors against Koshizuka & Oka up to the impact (T <= T_IMPACT)."""
    ref = reference()
    if ref is None or not log.rows:
        return {}
    rows = np.array(log.rows)
    inside = (ref[:, 0] <= rows[-1, 0] + 1e-9) & (ref[:, 0] <= T_IMPACT)
    z = np.interp(ref[inside, 0], rows[:, 0], rows[:, 1])
    rel = (z - ref[inside, 1]) / ref[inside, 1]
    return {
        "front_rms_error": float(np.sqrt(np.mean((z - ref[inside, 1]) ** 2))),
        "front_max_error": float(np.abs(z - ref[inside, 1]).max()),
        "front_relative_rms_error": float(np.sqrt(np.mean(rel**2))),
        "T_end": float(rows[-1, 0]),
        "particles_outside_tank": log.escaped,
    }


def figures(sim, out: Path, log: FrontLog) -> None:
    render_field(sim, "speed", out / "field_speed.png")
    run_figures(out, strip=5, time_label=lambda t: f"T = {t / T_SCALE:.2f}")
    rows = np.array(log.rows) if log.rows else np.zeros((0, 2))
    write_csv(out / "front.csv", {"T": rows[:, 0], "Z": rows[:, 1]})
    ref = reference()
    plot_comparison(
        out / "front.png", {"isph": (rows[:, 0], rows[:, 1])},
        {"Koshizuka & Oka 1996": (ref[:, 0], ref[:, 1])} if ref is not None else None,
        xlabel="T = t sqrt(2g/L)", ylabel="Z = z/L", title="dam-break surge front", dpi=120,
    )  # fmt: skip


def main(argv: list[str] | None = None, dim: int = 2) -> dict:
    name = "dam_break" if dim == 2 else "dam_break_3d"
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 20 if dim == 2 else 12, "case": name})
    parser.add_argument(
        "--T-end", dest="T_end", type=float, default=8.0 if dim == 2 else 6.0,
        help="end time in T = t sqrt(2g/L) units",
    )  # fmt: skip
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.T_end, dim)
    log = FrontLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log),
                    figures=lambda sim, out: figures(sim, out, log), observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
