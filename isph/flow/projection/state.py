"""What a run carries from one step to the next, as typed objects with state dicts.

A checkpoint is built from :meth:`StepState.state_dict` alone, so an entry cannot be
left out of it by accident: every field is either saved or declared transient
(rebuilt identically from the particle positions).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ...poisson import BACKENDS, PRECONDITIONERS
from ...poisson.backends import DEFAULT_BACKEND
from ...poisson.preconditioners import Embedded

__all__ = ["PreconditionerCache", "StepState", "ToleranceCache"]


@dataclass
class PreconditionerCache:
    """A preconditioner kept over steps: rebuilt after `max_age` uses, for another
    preconditioner name, or when more than `max_change` of its unknowns changed.

    The unknowns are labelled by particle id (`key`).  When the set changes by
    less than that (a free surface moving: 0.1-3 % of the unknowns between
    rebuilds in the 3D dam break), the hierarchy built on the old set is applied
    to the new one (:class:`isph.poisson.preconditioners.Embedded`: the kept
    unknowns through it, the new ones by Jacobi) instead of being built again;
    the CG iterations it needs are those of a fresh one (``docs/bench/step.md``).

    The factorisation is not saved; its source matrix is, with the unknowns it
    was built on, and a restored cache rebuilds the same preconditioner from it,
    so a resumed run preconditions exactly as the uninterrupted one.

    A backend that builds its own preconditioner from a name (petsc: PETSc's
    PC, set up inside each solve) gets the name back: the cache builds and
    keeps nothing for it (isph's preconditioner objects do not apply there).
    """

    max_age: int = 10
    max_change: float = 0.1
    name: str | None = None
    age: int = 0
    key: np.ndarray | None = None  # the particle ids of the unknowns it was built on
    matrix: sp.csr_matrix | None = None
    preconditioner: Any = None

    def get(
        self, A: sp.csr_matrix, name: str, key: np.ndarray, backend: str = DEFAULT_BACKEND
    ) -> tuple[Any, bool]:
        """(preconditioner for A on the unknowns with particle ids `key`, whether it
        was built now); for a backend without prebuilt preconditioners, (`name`,
        False) and the cache is left as it is."""
        if not BACKENDS.get(backend).prebuilt_preconditioners:
            return name, False
        if self.matrix is None or self.name != name or self.age >= self.max_age:
            return self._build(A, name, key), True
        same = self.key.shape == key.shape and np.array_equal(self.key, key)
        built = self.preconditioner is None  # restored: rebuild the same one
        if built:
            self.preconditioner = PRECONDITIONERS.get(name)(self.matrix)
        if same:
            self.age += 1
            return self.preconditioner, built
        embedded = Embedded(self.preconditioner, key, self.key, A.diagonal())
        if embedded.changed > self.max_change * self.key.size:
            return self._build(A, name, key), True
        self.age += 1
        return embedded, built

    def _build(self, A: sp.csr_matrix, name: str, key: np.ndarray) -> Any:
        # built from the kept copy, which a hierarchy that keeps its matrix shares
        self.name, self.age, self.key, self.matrix = name, 0, key.copy(), A.copy()
        self.preconditioner = PRECONDITIONERS.get(name)(self.matrix)
        return self.preconditioner

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if self.matrix is None:
            return {}, {}
        M = self.matrix
        arrays = {"data": M.data.copy(), "indices": M.indices.copy(), "indptr": M.indptr.copy(),
                  "key": self.key.copy()}  # fmt: skip
        return arrays, {"name": self.name, "age": self.age, "shape": list(M.shape)}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.preconditioner = None
        if not meta:
            self.name, self.age, self.key, self.matrix = None, 0, None, None
            return
        self.name, self.age = meta["name"], int(meta["age"])
        self.key = np.array(arrays["key"])
        self.matrix = sp.csr_matrix(
            (np.array(arrays["data"]), np.array(arrays["indices"]), np.array(arrays["indptr"])),
            shape=tuple(meta["shape"]),
        )


@dataclass
class ToleranceCache:
    """The pressure solve's ``rtol = "auto"`` resolved, re-estimated after `max_age` uses
    (the pressure's length scale changes slowly; see
    :func:`isph.poisson.tolerance.step_rtol`)."""

    max_age: int = 10
    value: float | None = None
    age: int = 0

    def get(self, estimate: Callable[[], float]) -> float:
        """The kept value, or a new one from `estimate()` when there is none or it is old."""
        if self.value is None or self.age >= self.max_age:
            self.value, self.age = float(estimate()), 0
        self.age += 1
        return self.value

    def state_dict(self) -> dict[str, Any]:
        return {"max_age": self.max_age, "value": self.value, "age": self.age}

    def load_state_dict(self, meta: dict[str, Any]) -> None:
        self.max_age = int(meta.get("max_age", 10))
        self.value, self.age = meta.get("value"), int(meta.get("age", 0))


#: the per-particle arrays of the step state (sliced to a step's active part, saved)
PER_PARTICLE = ("increment", "relaxation", "acceleration")


@dataclass
class StepState:
    """Step-to-step memory of the projection step.

    Attributes
    ----------
    increment : ndarray (n,) or None
        The last pressure increment of every particle (warm start of the next solve).
    relaxation : ndarray (n,) or None
        The last potential of the density relaxation's move (its warm start).
    acceleration, acceleration_dt
        The last explicit accelerations (n, d) and their dt (Adams-Bashforth 2).
    preconditioner : PreconditionerCache
    tolerance : ToleranceCache
        The resolved ``rtol = "auto"`` of the pressure solve.
    geometry : object
        Transient: a fixed frame's neighbours and operators (never saved; rebuilt
        identically from the positions).
    ids : ndarray of int or None
        Transient: the run's particle index of each particle of a restricted state
        (:meth:`restricted`; None: the run's own), the reused preconditioners'
        labels of their unknowns.
    """

    increment: np.ndarray | None = None
    relaxation: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    acceleration_dt: float | None = None
    preconditioner: PreconditionerCache = field(default_factory=PreconditionerCache)
    tolerance: ToleranceCache = field(default_factory=ToleranceCache)
    zero_sums: Any = None  # weights.ZeroSumSolver, made by the step (imports run one way)
    geometry: Any = None
    ids: np.ndarray | None = None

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
            acceleration_dt=self.acceleration_dt,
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
        self.acceleration_dt, self.preconditioner = part.acceleration_dt, part.preconditioner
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
        meta = {"acceleration_dt": self.acceleration_dt, "preconditioner": pc_meta,
                "max_age": self.preconditioner.max_age,
                "tolerance": self.tolerance.state_dict()}  # fmt: skip
        if self.zero_sums is not None:
            zs_arrays, meta["zero_sums"] = self.zero_sums.state_dict()
            arrays.update({f"zero_sums.{k}": v for k, v in zs_arrays.items()})
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        for name in PER_PARTICLE:
            setattr(self, name, _array(arrays.get(name)))
        self.acceleration_dt = meta.get("acceleration_dt")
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
            from .weights import ZeroSumSolver

            self.zero_sums = ZeroSumSolver()
            pre = "zero_sums."
            self.zero_sums.load_state_dict(
                {k[len(pre) :]: v for k, v in arrays.items() if k.startswith(pre)},
                meta["zero_sums"],
            )
        self.geometry = None


def _array(value: np.ndarray | None) -> np.ndarray | None:
    return None if value is None else np.array(value)
