"""How a Poisson system is solved: one options object for the solver's settings.

:class:`SolverOptions` is what a scene's solver settings give the step
(:meth:`isph.flow.scene.SolverSettings.options`), what
:meth:`isph.poisson.PoissonSystem.solve` takes, and what :func:`isph.poisson.solve`
hands its backend (:class:`~isph.poisson.backends.Backend`), checked and with the
tolerance resolved.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .backends import DEFAULT_BACKEND, get_backend
from .defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER, DEFAULT_RTOL

if TYPE_CHECKING:
    from .fallback import FallbackChain

__all__ = ["SolverOptions"]


@dataclass(frozen=True)
class SolverOptions:
    """How a Poisson system is solved, in scipy's terms.

    Attributes
    ----------
    method, preconditioner : str
        Names of the backend's methods and preconditioners (:mod:`isph.poisson.defaults`:
        QMR + AMG).
    rtol, atol, maxiter
        Stop when ||b - A u|| <= max(rtol ||b||, atol), or after `maxiter` iterations.
    backend : str
        Who solves the assembled system (:data:`isph.poisson.BACKENDS`).
    options : mapping, optional
        The backend's own options (PETSc's).
    fallback : FallbackChain, optional
        What takes over a failed solve (:mod:`isph.poisson.fallback`).
    restart : int, optional
        GMRES's restart length (30 by default; gmres only).
    stagnation : int, optional
        Stop a solve early when, at the rate of its last `stagnation` iterations, it
        would not converge within maxiter (off by default, :func:`isph.poisson.solve`).
    """

    method: str = DEFAULT_METHOD
    preconditioner: str = DEFAULT_PRECONDITIONER
    rtol: float = DEFAULT_RTOL
    atol: float = 0.0
    maxiter: int | None = None
    backend: str = DEFAULT_BACKEND
    options: Mapping[str, object] | None = None
    fallback: FallbackChain | None = None
    restart: int | None = None
    stagnation: int | None = None

    def check(self) -> SolverOptions:
        """Refuse unknown names and bad numbers (naming the field); returns self."""
        get_backend(self.backend).check(self.method, self.preconditioner, self.options)
        if self.fallback is not None:
            self.fallback.plan(self.method, self.preconditioner, self.maxiter,
                               backend=self.backend)  # fmt: skip
            for name in ("restart", "stagnation"):
                if getattr(self, name) is not None:
                    raise InputError(f"{name} is set by the fallback chain's links; got both")
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a finite number >= 0; got {value!r}")
        if self.maxiter is not None and not (isinstance(self.maxiter, int) and self.maxiter > 0):
            raise InputError(f"maxiter must be a positive integer or None; got {self.maxiter!r}")
        return self

    def krylov(self) -> dict:
        """The keywords of :func:`isph.poisson.solve` (but the preconditioner)."""
        out = dict(method=self.method, rtol=self.rtol, atol=self.atol, maxiter=self.maxiter,
                   backend=self.backend, options=self.options)  # fmt: skip
        for name in ("restart", "stagnation"):  # a fallback chain's links set their own
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out
