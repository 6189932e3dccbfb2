"""Lid-driven cavity: unit square, lid u = 1 at y = 1, compared with Ghia et al. (1982).

Writes ``centerline_u.csv`` (y, u along x = 0.5), ``centerline_v.csv`` (x, v
along y = 0.5), a PNG of both against Ghia's tables, frames and
``summary.json`` with the RMS errors at Ghia's 17 points.

The default frame is Eulerian (fixed particles with the convective term,
Lind & Stansby 2016): the velocity jump at the lid corners makes a pressure
singularity that sweeps Lagrangian particles into and out of the corners.
``--frame lagrangian`` runs the Lagrangian scheme with shifting.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from isph.case import case_arguments, run_case
from isph.figures import plot_panels, render_field
from isph.io import write_csv
from isph.operators import interpolate
from isph.scene import FluidBlock, OutputSettings, Scene, TimeSettings

REFERENCE = Path(__file__).resolve().parent / "reference"  # published tables, sources in README
GHIA = {100: "ghia_re100.csv", 1000: "ghia_re1000.csv"}


def make_scene(
    nx: int = 50, re: float = 100.0, t_end: float = 15.0, frame: str = "eulerian"
) -> Scene:
    """The cavity scene: walls on all sides, the top one sliding at u = 1."""
    effects = {
        "viscosity": {"nu": 1.0 / re},
        "moving_walls": {"velocity": {"y+": (1.0, 0.0)}},
    }
    if frame == "eulerian":
        effects["eulerian"] = {}
    else:
        effects["shifting"] = {"A": 2.0, "max_shift": 0.25}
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
    """Ghia's table (columns y, u, x, v) for this Reynolds number, if published here."""
    name = GHIA.get(round(re))
    path = REFERENCE / name if name else None
    return np.loadtxt(path, delimiter=",", skiprows=1) if path and path.exists() else None


def centerlines(sim, m: int = 65) -> tuple[np.ndarray, np.ndarray]:
    """(y, u) on x = 0.5 and (x, v) on y = 0.5, interpolated from the particles."""
    ps = sim.particles
    use = ps.kind < 2  # fluid and wall particles (walls carry the wall velocity)
    s = np.linspace(0.0, 1.0, m)
    u = interpolate(ps.x[use], np.c_[np.full(m, 0.5), s], ps.v[use, 0], sim.scene.h)
    v = interpolate(ps.x[use], np.c_[s, np.full(m, 0.5)], ps.v[use, 1], sim.scene.h)
    return np.c_[s, u], np.c_[s, v]


def validate(sim, re: float) -> dict:
    """RMS and max errors against Ghia at his 17 points."""
    ref = ghia(re)
    if ref is None:
        return {}
    ps = sim.particles
    use = ps.kind < 2
    u = interpolate(ps.x[use], np.c_[np.full(17, 0.5), ref[:, 0]], ps.v[use, 0], sim.scene.h)
    v = interpolate(ps.x[use], np.c_[ref[:, 2], np.full(17, 0.5)], ps.v[use, 1], sim.scene.h)
    return {
        "rms_u_vs_ghia": float(np.sqrt(np.mean((u - ref[:, 1]) ** 2))),
        "rms_v_vs_ghia": float(np.sqrt(np.mean((v - ref[:, 3]) ** 2))),
        "max_u_vs_ghia": float(np.abs(u - ref[:, 1]).max()),
        "max_v_vs_ghia": float(np.abs(v - ref[:, 3]).max()),
    }


def figures(sim, out: Path, re: float) -> None:
    """centerline_u.csv, centerline_v.csv and their plot against Ghia (PNG)."""
    render_field(sim, "speed", out / "field_speed.png")
    cu, cv = centerlines(sim)
    write_csv(out / "centerline_u.csv", {"y": cu[:, 0], "u": cu[:, 1]})
    write_csv(out / "centerline_v.csv", {"x": cv[:, 0], "v": cv[:, 1]})
    ref = ghia(re)
    label = "Ghia et al. 1982"
    plot_panels(out / "centerlines.png", [
        {"computed": {"isph": (cu[:, 1], cu[:, 0])},
         "reference": {label: (ref[:, 1], ref[:, 0])} if ref is not None else None,
         "xlabel": "u", "ylabel": "y", "title": f"u on x = 0.5, Re = {re:g}"},
        {"computed": {"isph": (cv[:, 0], cv[:, 1])},
         "reference": {label: (ref[:, 2], ref[:, 3])} if ref is not None else None,
         "xlabel": "x", "ylabel": "v", "title": f"v on y = 0.5, Re = {re:g}"},
    ], dpi=120)  # fmt: skip


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(
        __doc__.splitlines()[0], {"nx": 50, "t_end": 15.0, "case": "lid_driven_cavity"}
    )
    parser.add_argument("--re", type=float, default=100.0, help="Reynolds number U L / nu")
    parser.add_argument("--frame", choices=["eulerian", "lagrangian"], default="eulerian")
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.re, args.t_end or 15.0, args.frame)
    return run_case(
        scene,
        args,
        validate=lambda sim: validate(sim, args.re),
        figures=lambda sim, out: figures(sim, out, args.re),
    )


if __name__ == "__main__":
    main(sys.argv[1:])
