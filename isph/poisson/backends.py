"""Linear-algebra backends of the Poisson solver: ``isph`` (default) and ``petsc``.

A backend answers the two questions the solver asks: how to solve a given
sparse system (:func:`isph.poisson.solve`, one :class:`~isph.poisson.SolveResult`)
and how to run the particle pipeline of :func:`isph.poisson.solve_poisson`
(neighbours, assembly, gauge, solve).  ``isph`` runs both in this process with
isph's own Krylov methods on scipy's sparse matrices (``"scipy"``, its name until
2026-12-25, is still accepted; scipy's own Krylov loops are not faster, see
docs/benchmarks.md); ``petsc`` hands them to PETSc through petsc4py,
in one process or across the ranks of ``mpiexec -n P``
(:mod:`isph.poisson.petsc`, :mod:`isph.poisson.distributed`).

Each backend is registered by the module that implements its particle
pipeline (``problem`` for isph, ``distributed`` for petsc), so this module
imports no implementation and every layer can look a backend up by name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import BackendUnavailableError, InputError
from ..registry import Registry

__all__ = ["BACKENDS", "DEFAULT_BACKEND", "Backend", "get_backend"]

DEFAULT_BACKEND = "isph"


@dataclass(frozen=True)
class Backend:
    """A backend's entry points and the names it accepts.

    Attributes
    ----------
    name : str
    solve : callable
        ``solve(A, b, settings, *, x0, callback, prebuilt=None) -> SolveResult``:
        `settings` a :class:`~isph.poisson.options.SolverOptions` (method and
        preconditioner names, tolerances resolved, maxiter, restart, stagnation,
        PETSc options), `prebuilt` a preconditioner object to use instead of
        building the named one; arguments already checked and b scaled into the
        safe range (:func:`isph.poisson.solve`).
    poisson : callable
        ``poisson(setup) -> PoissonResult`` for a checked
        :class:`~isph.poisson.problem.PoissonSetup`.
    methods, preconditioners : Registry
        The method and preconditioner names it accepts (unknown ones raise
        :class:`~isph.errors.UnknownNameError` listing these).
    prebuilt_preconditioners : bool
        It takes isph's :class:`~isph.poisson.preconditioners.Preconditioner`
        objects (so callers may build and reuse them); otherwise only names.
    takes_options : bool
        It accepts an ``options`` mapping (PETSc's options database).
    takes_operators : bool
        It applies an :class:`~isph.poisson.operator.Operator` as it is; otherwise
        :func:`~isph.poisson.solve` hands it the operator assembled (``tocsr()``).
    missing : callable
        ``missing() -> str``: what is not installed ("" when it can run here).
    """

    name: str
    solve: Callable[..., Any]
    poisson: Callable[..., Any]
    methods: Registry
    preconditioners: Registry
    prebuilt_preconditioners: bool = False
    takes_options: bool = False
    takes_operators: bool = False
    missing: Callable[[], str] = lambda: ""

    def require(self) -> Backend:
        """Return self, or raise :class:`BackendUnavailableError` saying what to install."""
        why = self.missing()
        if why:
            raise BackendUnavailableError(f"backend={self.name!r} cannot run here: {why}")
        return self

    def check(self, method: str, preconditioner: object, options: object = None) -> None:
        """Raise :class:`~isph.errors.UnknownNameError` for a name this backend lacks,
        :class:`~isph.errors.InputError` for options it cannot take."""
        self.methods.get(method)
        if isinstance(preconditioner, str):
            self.preconditioners.get(preconditioner)
        if options is None:
            return
        if not self.takes_options:
            if options:
                raise InputError(f"options are PETSc options; backend={self.name!r} takes none")
            return
        if not isinstance(options, Mapping):
            raise InputError(
                f"options must be a mapping name -> value; got {type(options).__name__}"
            )
        for key, value in options.items():
            if not isinstance(key, str) or not key.lstrip("-"):
                raise InputError(f"options: keys must be option names (str); got {key!r}")
            if value is not None and not isinstance(value, str | bool | int | float):
                raise InputError(
                    f"options[{key!r}] must be a str, number, bool or None; "
                    f"got {type(value).__name__}"
                )


BACKENDS: Registry[Backend] = Registry("backend", argument="backend")


def get_backend(name: str) -> Backend:
    """The backend registered as `name`, checked to be installed here."""
    return BACKENDS.get(name).require()
