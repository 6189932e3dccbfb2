"""A term's memory of a per-particle value, kept by the run's particle index."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ParticleMemory"]


class ParticleMemory:
    """Values of some particles of a run, by their index in the run's particle set.

    A step may run on part of the particles (the active part,
    :meth:`~isph.flow.projection.state.StepState.restricted`), whose run indices it
    knows (:meth:`~isph.flow.projection.state.StepState.particle_ids`): it reads the
    values of its particles with :meth:`get` (zero for a particle without one) and
    keeps its new ones with :meth:`set` (which forgets the others).  A sort of the
    run's particles (:meth:`permute`) relabels them.
    """

    def __init__(self) -> None:
        self.ids: np.ndarray | None = None  # ascending run indices
        self.values: np.ndarray | None = None

    def get(self, ids: np.ndarray) -> np.ndarray | None:
        """The values of the particles `ids` (zero where none is kept); None before the
        first :meth:`set`."""
        if self.ids is None:
            return None
        if self.ids.shape == ids.shape and np.array_equal(self.ids, ids):
            return self.values.copy()  # the same particles as last time (most steps)
        out = np.zeros(ids.size)
        if self.ids.size:
            at = np.minimum(np.searchsorted(self.ids, ids), self.ids.size - 1)
            hit = self.ids[at] == ids
            out[hit] = self.values[at[hit]]
        return out

    def set(self, ids: np.ndarray, values: np.ndarray) -> None:
        """Keep `values` of the particles `ids` (and nothing of the others)."""
        ids = np.asarray(ids, dtype=np.int64)
        values = np.asarray(values, dtype=float)
        if ids.size > 1 and not (ids[1:] > ids[:-1]).all():
            order = np.argsort(ids, kind="stable")
            ids, values = ids[order], values[order]
        self.ids, self.values = ids.copy(), values.copy()

    def permute(self, order: np.ndarray) -> None:
        """Relabel after the run's particles were put in `order` (new k = old order[k])."""
        if self.ids is None:
            return
        new = np.empty_like(order)
        new[order] = np.arange(order.size)
        self.set(new[self.ids], self.values)

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if self.ids is None:
            return {}, {}
        return {"ids": self.ids.copy(), "values": self.values.copy()}, {}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.ids = self.values = None
        if "ids" in arrays:
            self.set(np.array(arrays["ids"]), np.array(arrays["values"]))
