"""Flow past a cylinder in a channel: Schaefer & Turek's benchmarks 2D-1 (Re 20) and 2D-2.

The scene and the comparison are :mod:`isph.apps.scenes.schaefer_turek`.  ``--res``
sets the particles across the cylinder's diameter, ``--benchmark`` the case (2D-1:
steady, U_max = 0.3; 2D-2: vortex shedding, U_max = 1.5).  Writes frames, the forces
on the cylinder and ``summary.json`` with the drag and lift coefficients and the
pressure difference (2D-2: their maxima and the Strouhal number) against the
published ranges.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.figures import run_figures
from isph.apps.scenes.schaefer_turek import BENCHMARKS, PressureLog, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"case": "schaefer_turek"})
    parser.add_argument("--res", type=int, default=20, help="particles across the diameter")
    parser.add_argument("--benchmark", choices=sorted(BENCHMARKS), default="2D-1")
    args = parser.parse_args(argv)
    scene = make_scene(args.res, args.benchmark)
    log = PressureLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log, args.benchmark),
                    figures=lambda sim, out: run_figures(out, records=sim.records),
                    observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
