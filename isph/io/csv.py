"""Small CSV tables (probes, validation data): a header row, then one row per record.

Columns are given as a dict name -> 1-D array. Floats are written with ``repr``
(shortest string that reads back to the same double), so :func:`read_csv` returns
the values written, bit for bit. Every write replaces the file atomically;
:func:`append_csv` rewrites the file with the new rows added, which keeps it whole
if the run is killed (the cost is linear in the file size: meant for tables of up
to some 10^5 rows, not for per-particle dumps).
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import atomic_write_text

__all__ = ["append_csv", "read_csv", "write_csv"]


def _columns(columns: Mapping[str, object]) -> tuple[list[str], list[list[object]]]:
    """Validate `columns`; return the header and the column values as Python lists."""
    if not isinstance(columns, Mapping) or not columns:
        raise InputError("columns must be a non-empty dict name -> 1-D array")
    names, values = [], []
    for name, col in columns.items():
        if not isinstance(name, str) or not name:
            raise InputError(f"columns keys must be non-empty strings; got {name!r}")
        a = np.asarray(col)
        if a.ndim != 1:
            raise InputError(f"columns[{name!r}] must be 1-D; got shape {a.shape}")
        if a.dtype.kind not in "biufU":
            raise InputError(f"columns[{name!r}] must hold numbers or strings; got dtype {a.dtype}")
        if a.dtype.kind == "b":
            a = a.astype(np.int64)
        names.append(name)
        values.append(a.tolist())  # Python floats: str() is repr(), exact round trip
    lengths = {len(v) for v in values}
    if len(lengths) != 1:
        sizes = ", ".join(f"{n}: {len(v)}" for n, v in zip(names, values, strict=True))
        raise InputError(f"columns must all have the same length; got {sizes}")
    return names, values


def _render(header: list[str] | None, values: list[list[object]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if header is not None:
        writer.writerow(header)
    writer.writerows(zip(*values, strict=True))
    return buf.getvalue()


def write_csv(path: str | os.PathLike[str], columns: Mapping[str, object]) -> Path:
    """Write a table (header + rows) to `path`, replacing it atomically."""
    names, values = _columns(columns)
    return atomic_write_text(path, _render(names, values))


def append_csv(path: str | os.PathLike[str], columns: Mapping[str, object]) -> Path:
    """Append rows to the table at `path` (created with a header if missing).

    The column names must equal the existing header, in order.
    """
    path = Path(path)
    names, values = _columns(columns)
    if not path.exists():
        return atomic_write_text(path, _render(names, values))
    old = path.read_text(encoding="utf-8")
    header = next(csv.reader(io.StringIO(old)), None)
    if header != names:
        raise InputError(f"columns {names} do not match the header of {path}: {header}")
    if old and not old.endswith("\n"):
        old += "\n"
    return atomic_write_text(path, old + _render(None, values))


def _parse_column(cells: list[str]) -> np.ndarray:
    """The narrowest of int64, float64, str that holds every cell."""
    for convert, dtype in ((int, np.int64), (float, np.float64)):
        try:
            return np.array([convert(c) for c in cells], dtype=dtype)
        except (ValueError, OverflowError):
            continue
    return np.array(cells, dtype=str)


def read_csv(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a table written by :func:`write_csv`: int64, float64 or str columns."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"path {path} is not an existing file")
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    if not rows:
        raise InputError(f"{path} is empty (no header row)")
    header, body = rows[0], rows[1:]
    if any(len(r) != len(header) for r in body):
        raise InputError(f"{path}: every row must have {len(header)} cells")
    cols = list(zip(*body, strict=True)) if body else [()] * len(header)
    return {name: _parse_column(list(c)) for name, c in zip(header, cols, strict=True)}
