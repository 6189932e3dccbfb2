"""The ``isph`` command line: ``isph verify``, ``isph bench poisson`` (more to come)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from .registry import Registry

__all__ = ["COMMANDS", "main"]

#: sub-command name -> (help, add_arguments(parser), run(args) -> exit code)
COMMANDS: Registry[tuple[str, Callable, Callable]] = Registry("command")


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


def _bench_arguments(p: argparse.ArgumentParser) -> None:
    from .bench import add_arguments

    add_arguments(p)


def _bench(args: argparse.Namespace) -> int:
    from .bench import run

    return run(args)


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
        p = sub.add_parser(name, help=help_, description=help_)
        add_arguments(p)
        p.set_defaults(run=run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``isph`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(args.run(args))


if __name__ == "__main__":
    sys.exit(main())
