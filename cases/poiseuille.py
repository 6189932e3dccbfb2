"""Start-up plane Poiseuille flow (Morris, Fox & Zhu 1997) against the series solution.

The scene (water between walls 1 mm apart, driven by a body force, periodic
along x), the profile log, the comparison with the series and the figures are
:mod:`isph.apps.scenes.poiseuille`.  Writes ``profiles.csv`` (y and u at each
sample time, with the series solution), a plot and ``summary.json`` with the
maximum error over u_max at each time and at steady state.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.poiseuille import SAMPLE_TIMES, Profiles, figures, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 20, "t_end": 1.0, "case": "poiseuille"})
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.t_end or 1.0)
    prof = Profiles()
    return run_case(scene, args, validate=lambda sim: validate(sim, prof),
                    figures=lambda sim, out: figures(sim, out, prof), observers=[prof],
                    stops=SAMPLE_TIMES)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
