"""Standing wave: a small cosine wave of one wavelength sloshing in a tank 2H wide.

The scene, the amplitude and energy log, the comparison with linear theory (period
from omega^2 = g k tanh kH, decay of a viscous wave) and the figures are
:mod:`isph.apps.scenes.standing_wave`.  ``--nx`` sets the particles over the depth
H; ``--periods`` the run's length in linear periods; ``--nu`` a viscosity (0, the
default: inviscid; sqrt(g H) H / nu = 1000 at 3.13e-3).  Writes ``wave.csv`` (t,
amplitude, wave energy), a plot against theory, frames and ``summary.json`` with
the period error, the decay rate and the wave energy's change.
"""

from __future__ import annotations

import sys

from isph.apps.case import case_arguments, run_case
from isph.apps.scenes.standing_wave import WaveLog, figures, make_scene, validate


def main(argv: list[str] | None = None) -> dict:
    parser = case_arguments(__doc__.splitlines()[0], {"nx": 40, "case": "standing_wave"})
    parser.add_argument("--periods", type=float, default=10.0, help="run length in periods")
    parser.add_argument("--nu", type=float, default=0.0, help="kinematic viscosity (0: none)")
    args = parser.parse_args(argv)
    scene = make_scene(args.nx, args.periods, args.nu)
    log = WaveLog()
    return run_case(scene, args, validate=lambda sim: validate(sim, log),
                    figures=lambda sim, out: figures(sim, out, log), observers=[log])  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
