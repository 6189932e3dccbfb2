"""2D dam break: a water column L wide and 2L high collapsing in a tank 4L wide.

Surge-front position Z = z/L against T = t sqrt(2 g / L), compared with the
experiment of Koshizuka & Oka (1996) (cases/reference/dambreak_front.csv).
Free surface, gravity, walls, shifting.  ``--nx`` sets the particles across
the initial column width; the default run covers T up to 3.  Writes
``front.csv`` (T, Z), a plot and ``summary.json`` with the RMS front error.
The front is the largest x of the fluid particles that belong to the main
body (at least 8 neighbours), so a detached droplet does not count.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from isph.case import case_arguments, run_case
from isph.figures import plot_comparison, render_field
from isph.io import write_csv
from isph.neighbours import find_neighbours
from isph.scene import FluidBlock, Scene, TimeSettings

L, G, RHO = 1.0, 9.81, 1000.0
T_SCALE = np.sqrt(L / (2 * G))  # t = T * T_SCALE
REFERENCE = Path(__file__).resolve().parent / "reference" / "dambreak_front.csv"


def make_scene(nx: int = 20, t_end_T: float = 3.0) -> Scene:
    return Scene(
        name="dam_break",
        dim=2,
        dx=L / nx,
        rho0=RHO,
        domain=((0.0, 0.0), (4 * L, 3 * L)),
        fluid=[FluidBlock((0.0, 0.0), (L, 2 * L))],
        walls=("x-", "x+", "y-"),
        effects={
            "gravity": {"g": (0.0, -G)},
            "viscosity": {"nu": 1e-6},
            "free_surface": {},
            "shifting": {"A": 2.0, "max_shift": 0.25},
        },
        time=TimeSettings(t_end=t_end_T * T_SCALE, cfl=0.15, force=0.05),
        initial_pressure=column_at_rest,
    )


def column_at_rest(x: np.ndarray) -> np.ndarray:
    """rho g (2L - y): the column stands in equilibrium before the gate goes."""
    return RHO * G * (2 * L - x[:, 1])


def front(sim) -> float:
    ps = sim.particles
    f = np.flatnonzero(ps.fluid)
    nl = find_neighbours(ps.x[f], sim.scene.h, support=2.0)
    body = nl.counts() >= 8
    return float(ps.x[f[body], 0].max() / L) if body.any() else float("nan")


class FrontLog:
    def __init__(self) -> None:
        self.rows: list[tuple[float, float]] = []
        self.next = 0.0

    def __call__(self, sim, record) -> None:
        T = sim.t / T_SCALE
        if T >= self.next - 1e-9:
            self.rows.append((T, front(sim)))
            self.next += 0.05


def reference() -> np.ndarray | None:
    if not REFERENCE.exists():
        return None
    return np.loadtxt(REFERENCE, delimiter=",", skiprows=1, usecols=(1, 2))


def validate(sim, log: FrontLog) -> dict:
    ref = reference()
    if ref is None or not log.rows:
        return {}
    rows = np.array(log.rows)
    inside = ref[:, 0] <= rows[-1, 0] + 1e-9
    z = np.interp(ref[inside, 0], rows[:, 0], rows[:, 1])
    rel = (z - ref[inside, 1]) / ref[inside, 1]
    return {
        "front_rms_error": float(np.sqrt(np.mean((z - ref[inside, 1]) ** 2))),
        "front_max_error": float(np.abs(z - ref[inside, 1]).max()),
        "front_relative_rms_error": float(np.sqrt(np.mean(rel**2))),
        "T_end": float(rows[-1, 0]),
    }


def figures(sim, out: Path, log: FrontLog) -> None:
    render_field(sim, "speed", out / "field_speed.png")
    rows = np.array(log.rows) if log.rows else np.zeros((0, 2))
    write_csv(out / "front.csv", {"T": rows[:, 0], "Z": rows[:, 1]})
    ref = reference()
    plot_comparison(
        out / "front.png", {"isph": (rows[:, 0], rows[:, 1])},
        {"Koshizuka & Oka 1996": (ref[:, 0], ref[:, 1])} if ref is not None else None,
        xlabel="T = t sqrt(2g/L)", ylabel="Z = z/L", title="dam-break surge front", dpi=120,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 20, "case": "dam_break"})
    parser.add_argument(
        "--T-end", dest="T_end", type=float, default=3.0, help="end time in T units"
    )
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.T_end)
    log = FrontLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log),
                    figures=lambda sim, out: figures(sim, out, log), observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
