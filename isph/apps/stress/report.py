"""The stress table: printed, and written as Markdown and CSV."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

from ...io import atomic_write_text
from .base import StressRow

__all__ = ["format_markdown", "format_text", "write_report"]

_FIELDS = ("case", "group", "mode", "criterion", "measured", "status", "seconds")


def _cells(row: StressRow) -> list[str]:
    return [row.case, row.group, row.mode, row.criterion, row.measured, row.status,
            f"{row.seconds:.2f}"]  # fmt: skip


def format_text(row: StressRow) -> str:
    """One row for the terminal: case, status, wall time, measured value, criterion."""
    return (
        f"{row.case:26s} {row.status:4s} {row.seconds:8.2f} s  {row.measured}\n"
        f"{'':26s} criterion: {row.criterion}"
    )


def format_markdown(rows: Sequence[StressRow], header: str = "") -> str:
    """The rows as a Markdown table (``|`` in a cell escaped), after `header`."""
    out = [header] if header else []
    out.append("| " + " | ".join(_FIELDS) + " |")
    out.append("|" + " --- |" * len(_FIELDS))
    for row in rows:
        out.append("| " + " | ".join(c.replace("|", "\\|") for c in _cells(row)) + " |")
    passed = sum(r.passed for r in rows)
    out.append(f"\n{passed} of {len(rows)} hard cases passed.\n")
    return "\n".join(out)


def write_report(rows: Sequence[StressRow], directory: Path, header: str = "") -> list[Path]:
    """Write ``stress.md`` and ``stress.csv`` into `directory` (atomically); their paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(_FIELDS)
    for row in rows:
        writer.writerow(_cells(row))
    md, table = directory / "stress.md", directory / "stress.csv"
    atomic_write_text(md, format_markdown(rows, header))
    atomic_write_text(table, buf.getvalue())
    return [md, table]
