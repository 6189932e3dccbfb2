"""What a run carries from one step to the next, as typed objects with state dicts.

A checkpoint is built from :meth:`StepState.state_dict` alone, so an entry cannot be
left out of it by accident: every field is either saved or declared transient
(rebuilt identically from the particle positions).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..integrators import SCHEMES, AdamsBashforth, TimeScheme
from .caches import PreconditionerCache, ToleranceCache
from .weights import ZeroSumSolver

if TYPE_CHECKING:
    from .step import StepOperators

__all__ = ["PreconditionerCache", "StepState", "ToleranceCache"]


#: the per-particle arrays of the step state (sliced to a step's active part, saved)
PER_PARTICLE = ("increment",)


@dataclass
class StepState:
    """Step-to-step memory of the projection step (a physics term keeps its own:
    :meth:`isph.flow.physics.Physics.state_dict`).

    Attributes
    ----------
    increment : ndarray (n,) or None
        The last pressure increment of every particle (warm start of the next solve).
    scheme : TimeScheme or None
        The time scheme of the explicit accelerations with its own history
        (:meth:`time_scheme`; None until the first step).
    preconditioner : PreconditionerCache
    tolerance : ToleranceCache
        The resolved ``rtol = "auto"`` of the pressure solve.
    geometry : StepOperators or None
        Transient: a fixed frame's neighbours and operators (never saved; rebuilt
        identically from the positions).
    ids : ndarray of int or None
        Transient: the run's particle index of each particle of a restricted state
        (:meth:`restricted`; None: the run's own), the reused preconditioners'
        labels of their unknowns.
    """

    increment: np.ndarray | None = None
    scheme: TimeScheme | None = None
    preconditioner: PreconditionerCache = field(default_factory=PreconditionerCache)
    tolerance: ToleranceCache = field(default_factory=ToleranceCache)
    zero_sums: ZeroSumSolver | None = None  # made by the step
    geometry: StepOperators | None = None
    ids: np.ndarray | None = None

    def time_scheme(self, name: str) -> TimeScheme:
        """The scheme `name` (:data:`~isph.flow.integrators.SCHEMES`) with its history,
        made fresh the first time or when the scene names another."""
        if self.scheme is None or self.scheme.NAME != name:
            self.scheme = SCHEMES.get(name)()
        return self.scheme

    def particle_ids(self, local: np.ndarray) -> np.ndarray:
        """The run's particle indices of this state's particles `local`."""
        return local if self.ids is None else self.ids[local]

    def restricted(self, idx: np.ndarray) -> StepState:
        """The state of the particles `idx` (the active part of a step): per-particle
        arrays sliced, the reused solver objects and the geometry shared."""
        ids = self.particle_ids(idx)
        zs = self.zero_sums
        if zs is not None:
            zs = dataclasses.replace(zs, last=None if zs.last is None else zs.last[idx], ids=ids)
        return StepState(
            **{
                k: None if getattr(self, k) is None else getattr(self, k)[idx] for k in PER_PARTICLE
            },
            scheme=None if self.scheme is None else self.scheme.restricted(idx),
            preconditioner=self.preconditioner,
            tolerance=self.tolerance,
            zero_sums=zs,
            geometry=self.geometry,
            ids=ids,
        )

    def permuted(self, order: np.ndarray) -> StepState:
        """The state of the particles put in `order` (:meth:`ParticleSet.permute`): the
        per-particle arrays permuted, the preconditioners rebuilt on their next use
        (their unknowns are labelled by the old order); a fixed frame's kept
        geometry is dropped."""
        out = self.restricted(order)
        out.preconditioner = PreconditionerCache(max_age=self.preconditioner.max_age)
        out.geometry, out.ids = None, self.ids
        if out.zero_sums is not None:
            fresh = PreconditionerCache(max_age=out.zero_sums.preconditioner.max_age)
            out.zero_sums = dataclasses.replace(out.zero_sums, preconditioner=fresh, ids=self.ids)
        return out

    def absorb(self, part: StepState, idx: np.ndarray, n: int) -> None:
        """Take over the state a restricted step left (zero off `idx`)."""

        def full(a: np.ndarray | None) -> np.ndarray | None:
            if a is None:
                return None
            out = np.zeros((n, *a.shape[1:]))
            out[idx] = a
            return out

        for k in PER_PARTICLE:
            setattr(self, k, full(getattr(part, k)))
        if part.scheme is not None:
            self.time_scheme(part.scheme.NAME).absorb(part.scheme, idx, n)
        self.preconditioner = part.preconditioner
        self.tolerance = part.tolerance
        self.zero_sums, self.geometry = part.zero_sums, part.geometry
        if self.zero_sums is not None:
            last = self.zero_sums.last
            self.zero_sums = dataclasses.replace(self.zero_sums, last=full(last), ids=self.ids)

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, JSON-able meta) of everything but the transient geometry."""
        arrays: dict[str, np.ndarray] = {}
        for name in PER_PARTICLE:
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value.copy()
        pc_arrays, pc_meta = self.preconditioner.state_dict()
        arrays.update({f"preconditioner.{k}": v for k, v in pc_arrays.items()})
        meta = {"preconditioner": pc_meta, "max_age": self.preconditioner.max_age,
                "tolerance": self.tolerance.state_dict()}  # fmt: skip
        if self.scheme is not None:
            scheme_arrays, scheme_meta = self.scheme.state_dict()
            arrays.update(scheme_arrays)
            meta.update(scheme_meta, scheme=self.scheme.NAME)
        if self.zero_sums is not None:
            zs_arrays, meta["zero_sums"] = self.zero_sums.state_dict()
            arrays.update({f"zero_sums.{k}": v for k, v in zs_arrays.items()})
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        for name in PER_PARTICLE:
            setattr(self, name, _array(arrays.get(name)))
        # a checkpoint from before the scheme was named holds AB2's history, if any
        name = meta.get("scheme", AdamsBashforth.NAME if "acceleration" in arrays else None)
        self.scheme = None
        if name is not None:
            self.time_scheme(name).load_state_dict(arrays, meta)
        pre = "preconditioner."
        self.preconditioner = PreconditionerCache(max_age=int(meta.get("max_age", 10)))
        self.preconditioner.load_state_dict(
            {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)},
            meta.get("preconditioner") or {},
        )
        self.tolerance = ToleranceCache()
        self.tolerance.load_state_dict(meta.get("tolerance") or {})
        self.zero_sums = None
        if "zero_sums" in meta:
            self.zero_sums = ZeroSumSolver()
            pre = "zero_sums."
            self.zero_sums.load_state_dict(
                {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)},
                meta["zero_sums"],
            )
        self.geometry = None


def _array(value: np.ndarray | None) -> np.ndarray | None:
    return None if value is None else np.array(value)
