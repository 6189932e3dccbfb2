"""Lid-driven cavity: unit square, lid u = 1 at y = 1, compared with Ghia et al. (1982).

The scene, the centreline window, the comparison with Ghia and the figures are
:mod:`isph.apps.scenes.cavity`; this script adds the options ``--re``, ``--frame``
and ``--average-from`` (the start of the averaging window, default the last
third) and writes ``centerline_u.csv``, ``centerline_v.csv``, a PNG of both
against Ghia's tables, frames and ``summary.json`` with the errors.
"""

from __future__ import annotations

import sys

import numpy as np

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.cavity import SAMPLE_EVERY, CenterlineWindow, figures, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(
        __doc__.splitlines()[0], {"nx": 50, "t_end": 15.0, "case": "lid_driven_cavity"}
    )
    parser.add_argument("--re", type=float, default=100.0, help="Reynolds number U L / nu")
    parser.add_argument("--frame", choices=["lagrangian", "eulerian"], default="lagrangian")
    parser.add_argument(
        "--average-from",
        type=float,
        default=None,
        metavar="T",
        help="start of the averaging window (default: 2/3 of the end time)",
    )
    args = parser.parse_args(argv)
    t_end = args.t_end or 15.0
    scene = make_scene(args.nx, args.re, t_end, args.frame)
    start = args.average_from if args.average_from is not None else 2.0 * t_end / 3.0
    start = SAMPLE_EVERY * np.ceil(start / SAMPLE_EVERY - 1e-9)
    window = CenterlineWindow(args.re, float(start))
    return run_case(
        scene,
        args,
        validate=lambda sim: validate(sim, window),
        figures=lambda sim, out: figures(sim, out, args.re, window),
        observers=[window],
        stops=window.times(t_end),
    )


if __name__ == "__main__":
    main(sys.argv[1:])
