"""The ``isph`` command line: ``isph run CASE``, ``isph verify``, ``isph stress``,
``isph study``, ``isph bench``, ``isph figures RUN_DIR``.

``isph run cases/lid_driven_cavity.py [case options]`` runs the script exactly
as ``python cases/lid_driven_cavity.py [case options]`` does: as ``__main__``,
with ``sys.argv`` = the script and its options and the script's folder first
on ``sys.path``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import runpy
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from ..registry import Registry

__all__ = ["COMMANDS", "main"]

#: sub-command name -> (help, add_arguments(parser), run(args) -> exit code); a command
#: whose add_arguments is None gets its arguments unparsed: run(argv list) -> exit code
COMMANDS: Registry[tuple[str, Callable, Callable]] = Registry("command")


def _run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "script",
        help="a case script (cases/lid_driven_cavity.py) or a scene file (scene.json, .toml)",
    )
    p.add_argument(
        "case_args", nargs=argparse.REMAINDER, metavar="...",
        help="the case's options (see: isph run SCRIPT --help)",
    )  # fmt: skip


def run_script(script: str, argv: Sequence[str] = ()) -> int:
    """Run `script` as ``python script *argv`` would (as __main__, sys.argv set).

    A :class:`SystemExit` raised by the script propagates, as with python; a scene
    the script or the file sets up wrongly (an :class:`~isph.errors.InputError`)
    prints one line and returns 2.
    """
    from ..errors import InputError

    path = Path(script)
    if not path.is_file():
        print(f"isph run: no such case script or scene file: {script}", file=sys.stderr)
        return 2
    from .scene_file import SCENE_SUFFIXES, run_scene_file  # the simulator, on demand

    saved_argv, saved_path = sys.argv, list(sys.path)
    try:
        if path.suffix.lower() in SCENE_SUFFIXES:  # a scene written as a file
            run_scene_file(path, argv)
            return 0
        sys.argv = [str(path), *argv]
        sys.path.insert(0, str(path.resolve().parent))
        runpy.run_path(str(path), run_name="__main__")
    except InputError as exc:
        print(f"isph run: {exc}", file=sys.stderr)
        return 2
    finally:
        sys.argv, sys.path[:] = saved_argv, saved_path
    return 0


def _run(args: argparse.Namespace) -> int:
    return run_script(args.script, args.case_args)


COMMANDS.add(
    "run",
    (
        "run a case script or a scene file with its options (isph run cases/CASE.py --help)",
        _run_arguments,
        _run,
    ),
)


def _verify_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="print only the summary line")


def _verify(args: argparse.Namespace) -> int:
    from .verification import run_verification

    lines: list[str] = []
    rows = run_verification(echo=lines.append if args.quiet else print)
    if args.quiet:
        print(lines[-1].strip())
    return 0 if all(r.passed for r in rows) else 1


COMMANDS.add(
    "verify",
    (
        "run the Poisson solver verification suite (exit 1 if a case misses its bound)",
        _verify_arguments,
        _verify,
    ),
)


def _stress_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true",
                   help="the small sizes only, about a minute (what CI runs)")  # fmt: skip
    p.add_argument("--case", action="append", metavar="NAME",
                   help="run only this hard case (repeatable; see --list)")  # fmt: skip
    p.add_argument("--list", action="store_true", help="list the hard cases and exit")
    p.add_argument("--out", default="output/stress",
                   help="folder of stress.md and stress.csv, and of the long rows' "
                   "checkpoints (runs/<case>: run again to continue, delete to start "
                   "afresh)")  # fmt: skip


def _stress(args: argparse.Namespace) -> int:
    import datetime
    import shlex

    from .stress import CASES, run_stress, write_report

    if args.list:
        for name in CASES:
            case = CASES.get(name)
            print(f"{name:38s} {case.group:10s} {'/'.join(case.modes):10s} {case.criterion}")
        return 0
    command = "isph stress" + "".join(f" {shlex.quote(a)}" for a in sys.argv[2:])
    rows = run_stress(quick=args.quick, names=args.case, workdir=Path(args.out))
    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    header = f"`{command}`, {when}, {'quick' if args.quick else 'full'} mode\n"
    for path in write_report(rows, Path(args.out), header):
        print(f"wrote {path}")
    return 0 if all(r.passed for r in rows) else 1


COMMANDS.add(
    "stress",
    ("the stress suite: one row per hard case (exit 1 if a row fails)", _stress_arguments,
     _stress),
)  # fmt: skip


def _study(argv: list[str]) -> int:
    """``isph study ...``: every argument goes to ``isph.apps.studies.command.main(argv)``."""
    if importlib.util.find_spec("isph.apps.studies.command") is None:
        print("isph study is not available yet", file=sys.stderr)
        return 2
    return int(importlib.import_module("isph.apps.studies.command").main(argv) or 0)


# add_arguments None: a pass-through command, run(argv) gets its arguments unparsed
COMMANDS.add("study", ("accuracy-versus-time studies (isph study --help)", None, _study))


def _figures_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run's output folder (particles.pvd)")
    p.add_argument("--field", default="speed", help="the colouring field (default: speed)")
    p.add_argument("--strip", type=int, default=4, metavar="N",
                   help="snapshots in strip_FIELD.png, 0: none (default: 4)")  # fmt: skip
    p.add_argument("--format", choices=["gif", "mp4"], default="gif",
                   help="of the animation (mp4 needs ffmpeg; default: gif)")  # fmt: skip
    p.add_argument("--fps", type=float, default=4.0, help="animation frames per second")


def _figures(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from .figures import run_figures, run_frames

    try:
        run_frames(args.run_dir)  # a folder without frames is an error here, not a warning
        paths = run_figures(args.run_dir, args.field, strip=args.strip, animation=args.format,
                            fps=args.fps)  # fmt: skip
    except InputError as exc:
        print(f"isph figures: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    return 0


COMMANDS.add(
    "figures",
    ("an animation and a strip of snapshots of a run's frames", _figures_arguments, _figures),
)


#: ``isph bench NAME``: name -> (help, module with add_arguments(p) and run(args))
BENCHES = {
    "poisson": ("Poisson pipeline against cKDTree + COO, solvers against the bandwidth floor",
                "isph.apps.bench.poisson"),
    "step": ("simulator time per step and per particle-step, split by stage",
             "isph.apps.bench.step"),
    "peers": ("the Taylor-Green step side by side with PySPH's ISPH (when installed)",
              "isph.apps.bench.peers"),
    "petsc": ("the isph backend against PETSc's solvers on 1 and 2 MPI ranks",
              "isph.apps.bench.petsc"),
    "krylov": ("isph's Krylov loops against scipy's on the step's pressure systems",
               "isph.apps.bench.krylov"),
}  # fmt: skip


def _bench_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    for name, (help_, module) in BENCHES.items():
        q = sub.add_parser(name, help=help_, description=help_)
        importlib.import_module(module).add_arguments(q)
        q.set_defaults(bench_module=module)


def _bench(args: argparse.Namespace) -> int:
    return int(importlib.import_module(args.bench_module).run(args) or 0)


COMMANDS.add(
    "bench", ("benchmarks (baseline and candidate in one process)", _bench_arguments, _bench)
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="isph", description="isph: incompressible SPH built on a verified Poisson solver"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        help_, add_arguments, run = COMMANDS[name]
        p = sub.add_parser(name, help=help_, description=help_, add_help=add_arguments is not None)
        if add_arguments is None:
            p.add_argument("argv", nargs=argparse.REMAINDER)
        else:
            add_arguments(p)
        p.set_defaults(run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``isph`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in COMMANDS and COMMANDS[argv[0]][1] is None:
        return int(COMMANDS[argv[0]][2](argv[1:]))
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args.run(args))


if __name__ == "__main__":
    sys.exit(main())
