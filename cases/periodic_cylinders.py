"""Stokes flow through a square array of cylinders: the drag against Sangani & Acrivos.

The scene and the comparison are :mod:`isph.apps.scenes.periodic_cylinders`.
``--nx`` sets the particles across the unit cell, ``--phi`` the solid fraction (a
row of Sangani & Acrivos' table: 0.05, 0.1, 0.2, 0.3, ...).  Writes frames, the
forces on the cylinder and ``summary.json`` with K and its error against the table,
and the surface-integrated drag against the driving force.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.figures import run_figures
from isph.apps.scenes.periodic_cylinders import make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 40, "case": "periodic_cylinders"})
    parser.add_argument("--phi", type=float, default=0.2, help="solid fraction of the array")
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.phi)
    return run_case(scene, args, validate=lambda sim: validate(sim, args.phi),
                    figures=lambda sim, out: run_figures(out, records=sim.records))  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
