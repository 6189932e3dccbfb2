"""Caches the step keeps between steps: a preconditioner reused over steps and the
pressure solve's resolved ``rtol = "auto"`` (each with a state dict for checkpoints)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ...poisson import BACKENDS, PRECONDITIONERS
from ...poisson.backends import DEFAULT_BACKEND
from ...poisson.preconditioners import Embedded

__all__ = ["PreconditionerCache", "ToleranceCache"]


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
