"""Step records as columns: the per-step history of a run in checkpoints and tables.

:func:`record_columns` turns a run's :class:`~isph.flow.projection.StepRecord` list
into arrays (``records.<field>``, ``records.timings.<stage>``,
``records.energy.<entry>``, ``records.forces.<solid>.<part>.<axis>``) and
:func:`records_from_columns` reads them back; a step's fallback links are one
string per step (:data:`LINK_SEPARATOR`).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from .projection import StepRecord

__all__ = [
    "DICT_FIELDS",
    "LINK_SEPARATOR",
    "column",
    "record_columns",
    "records_from_columns",
    "scalar_fields",
]

#: joins a step's fallback links in a record column (link names hold no comma)
LINK_SEPARATOR = ","
#: the record fields that are a dict of numbers a step (a column per key)
DICT_FIELDS = ("timings", "energy", "forces")


def scalar_fields() -> list[str]:
    """The record fields that are one number or string a step (all but the dicts)."""
    return [f.name for f in fields(StepRecord) if f.name not in DICT_FIELDS]


def column(records: list[StepRecord], name: str) -> np.ndarray:
    """One field of the records as an array; a list of link names as one string
    per step (``"gmres+ilu,direct"``, ``""`` for none)."""
    values = [getattr(r, name) for r in records]
    if name == "fallbacks":
        values = [LINK_SEPARATOR.join(v) for v in values]
    return np.asarray(values)


def record_columns(records: list[StepRecord]) -> dict[str, np.ndarray]:
    """Step records as arrays: ``records.<field>``, ``records.<dict field>.<key>``
    (a key a step does not have is NaN)."""
    cols = {f"records.{k}": column(records, k) for k in scalar_fields()}
    for name in DICT_FIELDS:
        for k in sorted({k for r in records for k in getattr(r, name)}):
            cols[f"records.{name}.{k}"] = np.asarray(
                [getattr(r, name).get(k, np.nan) for r in records]
            )
    return cols


def records_from_columns(arrays: dict[str, np.ndarray]) -> list[StepRecord]:
    """Inverse of :func:`record_columns` (NaN timings are left out)."""
    cols = {k: arrays[f"records.{k}"].tolist() for k in scalar_fields() if f"records.{k}" in arrays}
    if "fallbacks" in cols:
        cols["fallbacks"] = [_links(v) for v in cols["fallbacks"]]
    dicts = {}
    for name in DICT_FIELDS:
        pre = f"records.{name}."
        dicts[name] = {k[len(pre) :]: v.tolist() for k, v in arrays.items() if k.startswith(pre)}
    n = len(next(iter(cols.values()))) if cols else 0
    return [
        StepRecord(**{k: v[i] for k, v in cols.items()}, **_dicts_of_step(dicts, i))
        for i in range(n)
    ]


def _dicts_of_step(dicts: dict[str, dict[str, list]], i: int) -> dict[str, dict[str, float]]:
    """Step i's dict fields from their columns (NaN: the step had no such key)."""
    return {name: {k: v[i] for k, v in d.items() if v[i] == v[i]} for name, d in dicts.items()}


def _links(joined: str) -> list[str]:
    """Inverse of the fallbacks column: the link names of one step."""
    return joined.split(LINK_SEPARATOR) if joined else []
