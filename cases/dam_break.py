"""Dam break: a water column L wide and 2L high collapsing in a tank 4L wide.

The scene, the front log, the comparison with the experiment of Koshizuka &
Oka (1996) up to the impact on the far wall and the figures are
:mod:`isph.apps.scenes.dam_break`.  ``--nx`` sets the particles across the initial
column width; the default run covers T = t sqrt(2 g / L) up to 8 (the impact,
the run-up and the plunging wave).  In 3D (``cases/dam_break_3d.py``) the
column spans the tank's width.  Writes ``front.csv`` (T, Z), a plot, frames
and ``summary.json`` with the front errors (absolute and relative RMS) and
whether every particle stayed in the tank.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.dam_break import FrontLog, figures, make_scene, validate


def main(argv: list[str] | None = None, dim: int = 2, obstacle: bool = False) -> dict:
    name = ("dam_break" if dim == 2 else "dam_break_3d") + ("_obstacle" if obstacle else "")
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 20 if dim == 2 else 12, "case": name})
    parser.add_argument(
        "--T-end", dest="T_end", type=float, default=8.0 if dim == 2 else 6.0,
        help="end time in T = t sqrt(2g/L) units",
    )  # fmt: skip
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.T_end, dim, obstacle)
    log = FrontLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log),
                    figures=lambda sim, out: figures(sim, out, log), observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
