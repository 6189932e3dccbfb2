"""Run the registered hard cases of one mode, row by row."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from .base import CASES, StressRow, run_case
from .report import format_text

__all__ = ["GROUPS", "cases_for", "run_stress"]

#: table order of the groups; a group not listed (a new one) comes after these
GROUPS = ("poisson", "breakdown", "scale", "simulator")


def cases_for(quick: bool, names: Sequence[str] | None = None) -> list[str]:
    """Names of the cases that run in this mode (all of `names`, checked, if given)."""
    mode = "quick" if quick else "full"
    if names:
        return [CASES.get(n).name for n in names]
    names = [n for n in CASES if mode in CASES.get(n).modes]
    rank = {g: k for k, g in enumerate(GROUPS)}
    return sorted(names, key=lambda n: rank.get(CASES.get(n).group, len(GROUPS)))


def run_stress(
    quick: bool = False,
    names: Sequence[str] | None = None,
    echo: Callable[[str], None] = print,
    workdir: Path | None = None,
) -> list[StressRow]:
    """Run the cases of the mode (or `names`), echoing each row as it is done
    (the long rows checkpoint under `workdir`, see :func:`~.base.run_case`)."""
    rows = []
    for name in cases_for(quick, names):
        row = run_case(CASES.get(name), quick, workdir)
        echo(format_text(row))
        rows.append(row)
    passed = sum(r.passed for r in rows)
    echo(f"\n{passed} of {len(rows)} hard cases passed")
    return rows
