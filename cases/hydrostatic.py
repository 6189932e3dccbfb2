"""A tank at rest under gravity: pressure against rho g (H - y), particles at rest.

The scene (water 1 m deep in a tank 1 m wide, free surface on top), the speed
log, the comparison with rho g (H - y) and the figures are
:mod:`isph.apps.scenes.hydrostatic`.  Writes ``pressure.csv`` (y, p, p_exact), a
plot and ``summary.json`` with the largest pressure error over rho g H below
0.9 H and the largest speed over sqrt(g H) during the run.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.hydrostatic import MaxSpeed, figures, make_scene, validate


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
