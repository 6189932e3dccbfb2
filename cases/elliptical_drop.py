"""Elliptical drop: a circular drop stretched by its initial velocity (Monaghan 1994).

The scene, the semi-axis log, the comparison with the exact drop and the figures are
:mod:`isph.apps.scenes.elliptical_drop`.  ``--nx`` sets the particles across the
diameter.  Writes ``drop.csv`` (t, semi-axes, centre pressure, kinetic energy), a
plot against the exact semi-axes, frames and ``summary.json`` with the semi-axis,
pressure and kinetic-energy errors.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.elliptical_drop import DropLog, figures, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 40, "case": "elliptical_drop"})
    args = parser.parse_args(argv)
    scene = make_scene(args.nx)
    log = DropLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log),
                    figures=lambda sim, out: figures(sim, out, log), observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
