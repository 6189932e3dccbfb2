"""The fallback chain: what a Poisson solve that failed tries next.

:data:`DEFAULT_CHAIN` is the requested solve, then GMRES + ILU, then a direct
sparse LU solve for n <= 20,000:

* the requested solve runs with a stagnation window (:data:`STAGNATION_WINDOW`
  iterations, see :func:`isph.poisson.solvers.solve`), so a solve that would
  spend its whole maxiter without converging hands over early;
* GMRES cannot break down on a non-singular matrix (QMR, BiCG, CGS and
  BiCGSTAB can: a vanishing Lanczos scalar on indefinite or non-normal systems,
  such as the consistent Laplacian on a random cloud), and with right
  preconditioning its recurrence residual is the true one; ILU is the registered
  preconditioner that copes with indefinite, non-M-matrix rows (where Jacobi
  and AMG stagnate, see ``docs/stress.md``);
* a direct solve does not iterate, so it neither breaks down nor stagnates, but
  SuperLU's fill and time grow much faster than n (``docs/stress.md``), so it
  is the last link and only for small n.

Backends: the Krylov links run on the backend of the solve they serve
(``backend="petsc"``: PETSc's GMRES with its ILU, block Jacobi + ILU(0) across
ranks), so a chain is the same data for scipy and PETSc.  The direct link is
scipy-only: SuperLU in this process, on the whole matrix.  :func:`solve` (and
so :meth:`FallbackChain.solve`) holds the whole system on every rank, and the
link only takes n <= 20,000, so it runs as it is; the distributed particle
pipeline of :func:`isph.poisson.solve_poisson` with ``backend="petsc"`` holds
only its own rows on each rank and skips it (:class:`LinkSkipped`, said in the
message).

A link that raises a numerical error (a singular ILU or LU factorisation, a
preconditioner that refuses the matrix) counts as failed and the chain goes
on; argument errors are raised before any link runs.  The result says what
was fallen back to (``SolveResult.fallbacks``, and the message lists every
attempt).  Links are plain objects with ``name`` and ``attempt(...)``, so a
chain is data: ``FallbackChain((KrylovLink("bicgstab", "amg"), DirectLink()))``
or ``FallbackChain.from_names(["gmres+ilu", "direct"])``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.sparse.linalg as spla

from ..errors import InputError, SingularSystemError
from ..registry import Registry
from .backends import BACKENDS, DEFAULT_BACKEND, get_backend
from .krylov import norm
from .preconditioners import PRECONDITIONERS, Preconditioner, as_square_csr
from .solvers import SOLVERS, ConvergenceWarning, SolveResult, check_arguments, rhs_scale, solve

__all__ = [
    "DEFAULT_CHAIN",
    "LINKS",
    "STAGNATION_WINDOW",
    "ChainedSolves",
    "DirectLink",
    "FallbackChain",
    "KrylovLink",
    "LinkSkipped",
    "run_links",
]

#: iterations over which a link's residual rate is judged (the stagnation test)
STAGNATION_WINDOW = 200

#: errors that make a link fail without stopping the chain
_RECOVERABLE = (InputError, SingularSystemError, RuntimeError, np.linalg.LinAlgError)


class Link(Protocol):
    """One step of a chain: a name, a check of its names against a backend, and an
    attempt returning a SolveResult."""

    name: str

    def check(self, backend: str) -> None: ...

    def attempt(
        self, A, b, *, x0, rtol: float, atol: float, callback, build=None,
        backend: str = DEFAULT_BACKEND, options=None,
    ) -> SolveResult: ...  # fmt: skip


class LinkSkipped(Exception):
    """A link that does not apply to this system (too large for a direct solve, or
    a matrix spread over MPI ranks); the chain notes why and goes on."""


def _check_names(method: str, preconditioner: str) -> None:
    """Raise :class:`~isph.errors.UnknownNameError` unless some backend knows both names.

    scipy's registries are asked first (the default chain's links are made at
    import, before any backend registers); the solve checks a link against its
    own backend (:meth:`KrylovLink.check`).
    """
    if method in SOLVERS and preconditioner in PRECONDITIONERS:
        return
    for name in BACKENDS:
        engine = BACKENDS.get(name)
        if method in engine.methods and preconditioner in engine.preconditioners:
            return
    SOLVERS.get(method)  # the error lists the default backend's names
    PRECONDITIONERS.get(preconditioner)
    raise InputError(
        f"fallback link {method}+{preconditioner}: no backend has both this method and "
        "this preconditioner"
    )


@dataclass(frozen=True)
class KrylovLink:
    """A registered Krylov method with a registered preconditioner.

    Parameters
    ----------
    method, preconditioner : str
        A method and a preconditioner of the backend the chain runs on
        (``SOLVERS`` and ``PRECONDITIONERS`` for scipy).
    maxiter : int, optional
        The link's own iteration cap (default: ``default_maxiter(n)``).
    stagnation : int, optional
        Its stagnation window (None: run to maxiter).
    """

    method: str
    preconditioner: str
    maxiter: int | None = None
    stagnation: int | None = STAGNATION_WINDOW

    def __post_init__(self) -> None:
        _check_names(self.method, self.preconditioner)

    @property
    def name(self) -> str:
        return f"{self.method}+{self.preconditioner}"

    def check(self, backend: str) -> None:
        """Raise :class:`~isph.errors.UnknownNameError` if `backend` lacks a name."""
        BACKENDS.get(backend).check(self.method, self.preconditioner)

    def attempt(
        self, A, b, *, x0, rtol, atol, callback, build=None, backend=DEFAULT_BACKEND,
        options=None,
    ) -> SolveResult:  # fmt: skip
        """Solve with this link on `backend`; `build()`, if given, supplies the
        preconditioner (scipy: a caller's cache)."""
        t0 = time.perf_counter()
        precond: str | Preconditioner = self.preconditioner if build is None else build()
        t_build = time.perf_counter() - t0
        res = solve(
            A, b, method=self.method, preconditioner=precond, x0=x0, rtol=rtol, atol=atol,
            maxiter=self.maxiter, callback=callback, stagnation=self.stagnation,
            backend=backend, options=options,
        )  # fmt: skip
        res.timings["preconditioner"] += t_build
        res.preconditioner = self.preconditioner
        return res


@dataclass(frozen=True)
class DirectLink:
    """Sparse LU (SuperLU, symmetric mode, minimum degree on A^T + A) with
    iterative refinement, for systems of at most `max_n` unknowns.

    ``iterations`` counts the LU solves (1 + refinements); the history holds
    the relative residual of the start and after each.  Scipy-only: whatever
    the chain's backend, the factorisation runs here on the whole matrix (see
    the module docstring).
    """

    max_n: int = 20_000
    refinements: int = 2
    name: str = field(default="direct", init=False)

    def check(self, backend: str) -> None:
        """Nothing to check: the link names no method (it runs SuperLU for any backend)."""

    def attempt(
        self, A, b, *, x0, rtol, atol, callback, build=None, backend=DEFAULT_BACKEND,
        options=None,
    ) -> SolveResult:  # fmt: skip
        A = as_square_csr(A)
        n = A.shape[0]
        if n > self.max_n:
            raise LinkSkipped(f"n = {n:,} is above its max_n = {self.max_n:,}")
        scale = rhs_scale(b)  # the residual norms must not overflow (see solve)
        bs = b / scale
        bnorm = norm(bs)
        tol = max(rtol * bnorm, atol / scale)
        t0 = time.perf_counter()
        lu = spla.splu(
            A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
            options={"SymmetricMode": True},
        )  # fmt: skip
        t1 = time.perf_counter()
        x = np.zeros(n) if x0 is None else x0 / scale
        r = bs - A @ x
        history = [norm(r) / bnorm]
        for _ in range(1 + self.refinements):
            x = x + lu.solve(r)
            if not np.isfinite(x).all():
                raise SingularSystemError("the LU solve gave a non-finite solution")
            r = bs - A @ x
            history.append(norm(r) / bnorm)
            if callback is not None:
                callback(x * scale)
            if history[-1] * bnorm <= tol:
                break
        converged = bool(history[-1] * bnorm <= tol)
        what = "solved" if converged else "not solved to the tolerance"
        return SolveResult(
            x * scale, converged, len(history) - 1, history[-1], np.array(history), "direct",
            "none", f"{what} by sparse LU (relative residual {history[-1]:.3e})",
            {"preconditioner": t1 - t0, "solve": time.perf_counter() - t1},
        )  # fmt: skip


#: links by name besides "method+preconditioner" (parsed into a KrylovLink)
LINKS: Registry[Callable[[], Link]] = Registry("fallback link", argument="fallback")
LINKS.add("direct", DirectLink)


def link_from_name(name: str) -> Link:
    """``"direct"`` (or another name in ``LINKS``) or ``"method+preconditioner"``."""
    if name in LINKS:
        return LINKS.get(name)()
    method, plus, pc = str(name).partition("+")
    if not plus:
        raise InputError(
            f"fallback link {name!r} must be 'method+preconditioner' or one of: "
            + ", ".join(LINKS.names())
        )
    return KrylovLink(method, pc)


@dataclass(frozen=True)
class FallbackChain:
    """The requested solve, then `links` in order until one converges.

    Parameters
    ----------
    links : tuple of links
        Tried in order after the requested solve; a Krylov link equal to the
        requested method + preconditioner is skipped.
    stagnation : int, optional
        Stagnation window of the requested solve (None: run it to maxiter).
    """

    links: tuple = (KrylovLink("gmres", "ilu"), DirectLink())
    stagnation: int | None = STAGNATION_WINDOW

    @classmethod
    def from_names(cls, names: Sequence[str], stagnation: int | None = STAGNATION_WINDOW):
        """A chain from link names, e.g. ``["gmres+ilu", "direct"]``."""
        return cls(tuple(link_from_name(n) for n in names), stagnation)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(link.name for link in self.links)

    def plan(
        self,
        method: str,
        preconditioner: str,
        maxiter: int | None = None,
        start: str | None = None,
        backend: str = DEFAULT_BACKEND,
    ) -> tuple[KrylovLink, list[Link]]:
        """The requested link and the links to try in order, for a solve on `backend`.

        Parameters
        ----------
        method, preconditioner : str
            The requested solve's names.
        maxiter : int, optional
            Its iteration cap.
        start : str, optional
            Drop the links before the one of this name.
        backend : str
            Every link is checked against this backend's names here, before any runs.

        Returns
        -------
        (KrylovLink, list of links)
            The requested link, and the links to try, in order.
        """
        requested = KrylovLink(method, preconditioner, maxiter, self.stagnation)
        chain = [requested, *(k for k in self.links if k.name != requested.name)]
        if start is not None:
            names = [k.name for k in chain]
            if start not in names:
                raise InputError(f"start={start!r} is not a link of this chain: {names}")
            chain = chain[names.index(start) :]
        for link in chain:
            link.check(backend)
        return requested, chain

    def solve(
        self,
        A: object,
        b: np.ndarray,
        *,
        method: str = "qmr",
        preconditioner: str | Preconditioner = "jacobi",
        x0: np.ndarray | None = None,
        rtol: float = 1e-8,
        atol: float = 0.0,
        maxiter: int | None = None,
        callback: Callable[[np.ndarray], object] | None = None,
        build: Callable[[], Preconditioner] | None = None,
        start: str | None = None,
        backend: str = DEFAULT_BACKEND,
        options: Mapping[str, object] | None = None,
    ) -> SolveResult:
        """Solve A x = b as :func:`~isph.poisson.solvers.solve` does, falling back on failure.

        Parameters
        ----------
        A, b, method, preconditioner, x0, rtol, atol, maxiter, callback, backend
            As in :func:`~isph.poisson.solvers.solve` (`preconditioner` may be a
            prebuilt object, named after its ``name``; isph backend only).
            The Krylov links run on `backend`, the direct link with SuperLU here.
        build : callable, optional
            Builds the requested preconditioner (a caller's cache; isph backend
            only); its errors make the requested solve fail like any link's.
        start : str, optional
            Begin at the link of this name (e.g. the one that solved the
            previous system with the same matrix), skipping those before it.
        options : mapping, optional
            PETSc options of the requested solve (petsc backend).  The fallback
            links run without them: an option such as ``ksp_type`` would make a
            link another solver than its name says.

        Returns
        -------
        SolveResult
            Of the link that converged, with ``fallbacks`` naming the links
            tried after the requested one, ``iterations`` and ``timings``
            summed over every attempt, and a message listing them; if none
            converged, the attempt with the smallest residual, ``converged=False``
            (and a :class:`ConvergenceWarning`).

        Raises
        ------
        InputError
            Bad arguments (checked by the requested solve before it runs).
        SingularSystemError
            No link produced an iterate (every factorisation failed).
        """
        engine = get_backend(backend)
        engine.check(method, preconditioner, options)
        A, b, x0 = check_arguments(
            A, b, x0, method=method, rtol=rtol, atol=atol, maxiter=maxiter, callback=callback,
            backend=backend,
        )  # fmt: skip
        pc_name = preconditioner if isinstance(preconditioner, str) else preconditioner.name
        requested, chain = self.plan(method, pc_name, maxiter, start, backend)
        if build is None and not isinstance(preconditioner, str):
            build = lambda: preconditioner  # noqa: E731 - the prebuilt object

        def attempt(link: Link, x0: np.ndarray | None) -> SolveResult:
            own = link is requested
            return link.attempt(
                A, b, x0=x0, rtol=rtol, atol=atol, callback=callback,
                build=build if own else None, backend=backend, options=options if own else None,
            )  # fmt: skip

        return run_links(chain, requested, x0, attempt)


def run_links(
    chain: Sequence[Link],
    requested: Link,
    x0: np.ndarray | None,
    attempt: Callable[[Link, np.ndarray | None], SolveResult],
) -> SolveResult:
    """Try the links in order until one converges; see :meth:`FallbackChain.solve`.

    Parameters
    ----------
    chain : sequence of links
        From :meth:`FallbackChain.plan`, the requested link first (unless a
        start skipped it).
    requested : link
        The requested solve (not counted in ``fallbacks``).
    x0 : ndarray or None
        The caller's start; later links start at the best iterate so far.
    attempt : callable
        ``attempt(link, x0) -> SolveResult`` runs one link.  A link that raises
        :class:`LinkSkipped` or a numerical error is noted and the chain goes
        on.  :meth:`FallbackChain.solve` runs a link on a whole matrix; the petsc
        backend's particle pipeline on its KSPs (:mod:`isph.poisson.distributed`).

    Returns
    -------
    SolveResult
        As :meth:`FallbackChain.solve` describes.
    """
    notes: list[str] = []
    results: list[SolveResult] = []
    tried: list[str] = []  # links other than the requested one, in order
    iterations, timings = 0, {"preconditioner": 0.0, "solve": 0.0}
    start = x0
    for link in chain:
        if link is not requested:
            tried.append(link.name)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                res = attempt(link, start)
        except LinkSkipped as exc:
            notes.append(f"{link.name} skipped: {exc}")
            continue
        except _RECOVERABLE as exc:  # arguments were checked: this is the link's failure
            notes.append(f"{link.name} failed: {exc}")
            continue
        iterations += res.iterations
        for key in timings:
            timings[key] += res.timings.get(key, 0.0)
        notes.append(f"{link.name}: {res.message}")
        results.append(res)
        if res.converged:
            break
        start = min(results, key=lambda r: r.residual_norm).x  # the best iterate so far
    if not results:
        raise SingularSystemError(
            "no link of the fallback chain produced a solution: " + "; ".join(notes)
        )
    best = results[-1] if results[-1].converged else min(results, key=lambda r: r.residual_norm)
    best.fallbacks, best.iterations, best.timings = tried, iterations, timings
    if tried or not best.converged:
        best.message = "; ".join(notes) + (f"; fell back to {' -> '.join(tried)}" if tried else "")
    if not best.converged:
        warnings.warn(f"fallback chain: {best.message}", ConvergenceWarning, stacklevel=3)
    return best


class ChainedSolves:
    """Several solves with one matrix through a chain (a Poisson problem's main,
    gauge and polish solves).

    ``fallbacks`` collects the links used, in order; once a link solved one
    system, ``start`` is that link, so the next solve begins there (the links
    before it would fail again on the same matrix).
    """

    def __init__(self, chain: FallbackChain) -> None:
        self.chain = chain
        self.fallbacks: list[str] = []
        self.start: str | None = None

    def record(self, res: SolveResult) -> SolveResult:
        """Take note of one solve's result; return it."""
        for link in res.fallbacks:
            if link not in self.fallbacks:
                self.fallbacks.append(link)
        if res.converged and res.fallbacks:
            self.start = res.fallbacks[-1]
        return res


#: what :func:`isph.poisson.solve_poisson` and the simulator use with ``fallback=True``
DEFAULT_CHAIN = FallbackChain()
