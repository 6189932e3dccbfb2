"""``isph study``: what accuracy costs in time.

::

    isph study poisson       [--quick] [--only resolution,solvers,...] [--out DIR] [--figures DIR]
    isph study cavity        [--quick | --medium] [--out DIR] [--figures DIR]
    isph study taylor-green  [--quick | --medium] [--out DIR] [--figures DIR]

Each study writes into ``output/study/<name>/`` (``--out``): ``runs.csv``
(every run: settings, error, iterations, time split), ``results.md`` (the
headline numbers and tables) and PNG plots (error against time with the Pareto
front, observed order against resolution, iterations against n).
``--figures DIR`` also copies the headline plot (error against time,
:data:`README_FIGURES`) there as ``<name>_<plot>.png`` (the README's figures
live in ``docs/figures``); ``--report-only`` rebuilds the report from an
existing ``runs.csv``.  ``--quick`` finishes in about a minute.

The solver tolerance rule ``rtol = "auto"`` is :func:`auto_rtol`
(:mod:`isph.poisson.tolerance`).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from ...poisson.tolerance import AutoTolerance, auto_rtol, discretisation_error, rtol_for_error

__all__ = [
    "STUDIES",
    "AutoTolerance",
    "auto_rtol",
    "discretisation_error",
    "main",
    "rtol_for_error",
]

STUDIES = ("poisson", "cavity", "taylor-green")
POISSON_SWEEPS = ("resolution", "problems", "solvers", "tolerance", "kernels")
#: the plots ``--figures`` copies (the README shows them)
README_FIGURES = ("error_vs_time.png",)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="isph study",
        description="What accuracy costs in time: error against wall time of the Poisson "
        "solver (manufactured problems) and of two flows (lid-driven cavity, Taylor-Green).",
    )
    p.add_argument("name", choices=STUDIES, help="which study")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="tiny sizes: about a minute (tests, CI)")
    size.add_argument("--medium", action="store_true", help="flows: medium sizes and end times")
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default output/study/NAME)"
    )
    p.add_argument(
        "--figures", type=Path, default=None, help="also copy the headline plot here (README)"
    )
    p.add_argument(
        "--only",
        default=None,
        help=f"poisson: comma-separated sub-sweeps of {','.join(POISSON_SWEEPS)}",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="poisson: time each run as the fastest of this many identical solves (default 1)",
    )
    p.add_argument("--report-only", action="store_true", help="rebuild the report from runs.csv")
    p.add_argument("--quiet", action="store_true", help="no line per run")
    return p


def _run(args: argparse.Namespace, out: Path, mode: str, echo) -> list[dict]:
    from .records import read_rows

    if args.report_only:
        return read_rows(out / "runs.csv")
    if args.name == "poisson":
        from .poisson import run_poisson_study

        only = tuple(args.only.split(",")) if args.only else None
        mode = "quick" if mode == "quick" else "full"
        return run_poisson_study(out, mode, only, echo, args.repeat).rows
    from .flows import run_flow_study

    return run_flow_study(args.name, out, mode, echo).rows


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``isph study`` (the CLI passes its arguments here)."""
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    unknown = set(args.only.split(",") if args.only else ()) - set(POISSON_SWEEPS)
    if unknown:
        parser.error(f"--only: unknown sub-sweeps {sorted(unknown)}; choose from {POISSON_SWEEPS}")
    mode = "quick" if args.quick else "medium" if args.medium else "full"
    out = args.out if args.out is not None else Path("output") / "study" / args.name
    out.mkdir(parents=True, exist_ok=True)
    echo = (lambda s: None) if args.quiet else (lambda s: print(s, flush=True))
    t0 = time.perf_counter()
    rows = _run(args, out, mode, echo)
    if args.name == "poisson":
        from .poisson_report import summary_lines, write_poisson_report

        plots, lines = write_poisson_report(rows, out), summary_lines(rows)
    else:
        from .flow_report import flow_summary_lines, write_flow_report

        plots, lines = write_flow_report(args.name, rows, out), flow_summary_lines(rows)
    if args.figures is not None:
        args.figures.mkdir(parents=True, exist_ok=True)
        for path in (p for p in plots if p.name in README_FIGURES):
            shutil.copyfile(path, args.figures / f"{args.name.replace('-', '_')}_{path.name}")
    for line in lines:
        print(line)
    print(f"isph study {args.name}: {len(rows)} runs in {time.perf_counter() - t0:.0f} s -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
