"""Taylor-Green vortex: periodic unit square, Re = 100, against the analytic decay.

The scene (Lagrangian particles with Fickian shifting on a jittered lattice),
the energy log, the comparison with the analytic solution and the figures are
:mod:`isph.apps.scenes.taylor_green`; this script adds ``--re`` and writes
``energy.csv`` (t, ke, ke_exact, l1_velocity), a plot and ``summary.json``
with the L1 velocity error at the end and the decay-rate error.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.taylor_green import EnergyLog, figures, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(
        __doc__.splitlines()[0], {"nx": 50, "t_end": 2.0, "case": "taylor_green"}
    )
    parser.add_argument("--re", type=float, default=100.0, help="Reynolds number")
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.re, args.t_end or 2.0)
    log = EnergyLog(args.re)
    return run_case(
        scene,
        args,
        validate=lambda sim: validate(sim, log),
        figures=lambda sim, out: figures(sim, out, log),
        observers=[log],
    )


if __name__ == "__main__":
    main(sys.argv[1:])
