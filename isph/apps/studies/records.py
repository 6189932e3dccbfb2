"""The rows of a study: CSV written after every run, Pareto fronts, observed orders, Markdown.

A row is a flat dict (setting and measurement names -> numbers or strings).
:class:`RunTable` rewrites its CSV after every run, so a study that stops
loses nothing already measured.
"""

from __future__ import annotations

import math
import numbers
import statistics
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from ...io import read_csv, write_csv

__all__ = [
    "RunTable",
    "add_orders",
    "group_by",
    "markdown_table",
    "observed_orders",
    "pareto_front",
    "ratio_stats",
    "read_rows",
]


def _is_number(v: object) -> bool:
    return isinstance(v, numbers.Number | np.number) and not isinstance(v, str)


class RunTable:
    """The runs of one study, kept in memory and in ``path`` (CSV)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.rows: list[dict] = []

    def add(self, row: dict) -> dict:
        self.rows.append(row)
        self.write()
        return row

    def columns(self) -> list[str]:
        names: dict[str, None] = {}
        for r in self.rows:
            names.update(dict.fromkeys(r))
        return list(names)

    def write(self) -> Path | None:
        if not self.rows:
            return None
        cols = {}
        for name in self.columns():
            values = [r.get(name) for r in self.rows]
            if all(v is None or _is_number(v) for v in values):
                cols[name] = np.array([math.nan if v is None else float(v) for v in values])
            else:
                cols[name] = np.array(["" if v is None else str(v) for v in values])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return write_csv(self.path, cols)


def read_rows(path: str | Path) -> list[dict]:
    """The rows of a study CSV as dicts (numbers as float or int, text as str)."""
    cols = read_csv(path)
    values: dict[str, list] = {}
    for name, col in cols.items():
        if col.dtype.kind == "f":
            finite = col[np.isfinite(col)]
            integral = finite.size > 0 and bool(np.all(finite == np.round(finite)))
            cast = int if integral else float
            values[name] = [cast(v) if math.isfinite(v) else None for v in col.tolist()]
        elif col.dtype.kind == "U":
            values[name] = [v if v != "" else None for v in col.tolist()]
        else:
            values[name] = col.tolist()
    n = len(next(iter(values.values()))) if values else 0
    return [{k: v[i] for k, v in values.items()} for i in range(n)]


def group_by(rows: Iterable[dict], *keys: str) -> dict[tuple, list[dict]]:
    """Rows grouped by the values of `keys`, in order of first appearance."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return groups


def pareto_front(cost: Sequence[float], error: Sequence[float]) -> np.ndarray:
    """Indices of the points no other point beats in both cost and error, by cost.

    A point is on the front when every cheaper point has a larger error.
    """
    c, e = np.asarray(cost, dtype=float), np.asarray(error, dtype=float)
    ok = np.flatnonzero(np.isfinite(c) & np.isfinite(e) & (e > 0))
    front, best = [], math.inf
    for i in ok[np.lexsort((e[ok], c[ok]))]:
        if e[i] < best:
            front.append(i)
            best = e[i]
    return np.array(front, dtype=int)


def observed_orders(spacing: Sequence[float], error: Sequence[float]) -> list[float | None]:
    """Order between consecutive refinements: log(e_prev / e) / log(dx_prev / dx).

    The rows must be sorted by decreasing spacing; the first has no order (None).
    """
    out: list[float | None] = [None] if len(spacing) else []
    for k in range(1, len(spacing)):
        e0, e1, h0, h1 = error[k - 1], error[k], spacing[k - 1], spacing[k]
        good = e0 > 0 and e1 > 0 and h0 != h1 and math.isfinite(e0) and math.isfinite(e1)
        out.append(math.log(e0 / e1) / math.log(h0 / h1) if good else None)
    return out


def add_orders(rows: list[dict], series: Sequence[str], spacing: str = "dx") -> None:
    """Set ``observed_order`` on every row with an error, from the previous level of
    its series (the rows sharing the values of `series`)."""
    for group in group_by(rows, *series).values():
        ok = sorted((r for r in group if r.get("error")), key=lambda r: -r[spacing])
        orders = observed_orders([r[spacing] for r in ok], [r["error"] for r in ok])
        for r, order in zip(ok, orders, strict=True):
            r["observed_order"] = order


def _cell(v: object, fmt: str | Callable | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if callable(fmt):
        return fmt(v)
    if fmt and _is_number(v):
        return format(v, fmt)
    if isinstance(v, float):
        return format(v, ".4g")
    return str(v)


def markdown_table(
    rows: Iterable[dict], columns: Sequence[str], formats: dict | None = None
) -> str:
    """A Markdown table of `columns` (formats: column -> format spec or callable)."""
    formats = formats or {}
    lines = [
        "| " + " | ".join(columns) + " |",
        "|" + "|".join(" --- " for _ in columns) + "|",
    ]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c), formats.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def ratio_stats(pairs: Sequence[dict], timed: Sequence[dict]) -> dict:
    """Medians and extremes of paired runs' ratios (``error_ratio``,
    ``iterations_ratio`` over `pairs`; ``time_ratio``, ``solve_ratio`` over the
    `timed` pairs, those long enough to time)."""
    out = {
        "pairs": len(pairs),
        "error_ratio_median": statistics.median(p["error_ratio"] for p in pairs),
        "error_ratio_max": max(p["error_ratio"] for p in pairs),
        "iterations_ratio_median": statistics.median(p["iterations_ratio"] for p in pairs),
        "timed_pairs": len(timed),
    }
    if timed:
        tr = [p["time_ratio"] for p in timed]
        out.update(
            time_ratio_median=statistics.median(tr),
            time_ratio_min=min(tr),
            time_ratio_max=max(tr),
            slower=sum(t > 1.0 for t in tr),
            solve_ratio_median=statistics.median(p["solve_ratio"] for p in timed),
            solve_ratio_max=max(p["solve_ratio"] for p in timed),
        )
    return out
