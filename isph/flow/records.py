"""Step records as columns: the per-step history of a run in checkpoints and tables.

:func:`record_columns` turns a run's :class:`~isph.flow.projection.StepRecord` list
into arrays (``records.<field>``, ``records.timings.<stage>``) and
:func:`records_from_columns` reads them back; a step's fallback links are one
string per step (:data:`LINK_SEPARATOR`).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from .projection import StepRecord

__all__ = ["LINK_SEPARATOR", "column", "record_columns", "records_from_columns", "scalar_fields"]

#: joins a step's fallback links in a record column (link names hold no comma)
LINK_SEPARATOR = ","


def scalar_fields() -> list[str]:
    """The record fields that are one number or string a step (all but the timings)."""
    return [f.name for f in fields(StepRecord) if f.name != "timings"]


def column(records: list[StepRecord], name: str) -> np.ndarray:
    """One field of the records as an array; a list of link names as one string
    per step (``"gmres+ilu,direct"``, ``""`` for none)."""
    values = [getattr(r, name) for r in records]
    if name == "fallbacks":
        values = [LINK_SEPARATOR.join(v) for v in values]
    return np.asarray(values)


def record_columns(records: list[StepRecord]) -> dict[str, np.ndarray]:
    """Step records as arrays: ``records.<field>``, ``records.timings.<key>``
    (a stage a step did not time is NaN)."""
    cols = {f"records.{k}": column(records, k) for k in scalar_fields()}
    for k in sorted({k for r in records for k in r.timings}):
        cols[f"records.timings.{k}"] = np.asarray([r.timings.get(k, np.nan) for r in records])
    return cols


def records_from_columns(arrays: dict[str, np.ndarray]) -> list[StepRecord]:
    """Inverse of :func:`record_columns` (NaN timings are left out)."""
    cols = {k: arrays[f"records.{k}"].tolist() for k in scalar_fields() if f"records.{k}" in arrays}
    if "fallbacks" in cols:
        cols["fallbacks"] = [_links(v) for v in cols["fallbacks"]]
    pre = "records.timings."
    timings = {k[len(pre) :]: v.tolist() for k, v in arrays.items() if k.startswith(pre)}
    n = len(next(iter(cols.values()))) if cols else 0
    return [
        StepRecord(
            **{k: v[i] for k, v in cols.items()},
            timings={k: v[i] for k, v in timings.items() if v[i] == v[i]},  # drop NaN
        )
        for i in range(n)
    ]


def _links(joined: str) -> list[str]:
    """Inverse of the fallbacks column: the link names of one step."""
    return joined.split(LINK_SEPARATOR) if joined else []
