"""Krylov solvers for the pressure Poisson system: qmr (default), cg, gmres, bicg, cgs, bicgstab.

Every method has scipy's signature ::

    f(A, b, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, M=None, callback=None)
        -> (x, info, history)

`M` applies :math:`M^{-1}` (a :class:`~isph.poisson.preconditioners.Preconditioner`,
any object with ``matvec``/``rmatvec``, or None).  QMR takes `M` as its left
preconditioner :math:`M_1` (:math:`M_2 = I`), which hides scipy's ``M1``/``M2``
split; when :math:`S A` is symmetric (:math:`S = \\operatorname{diag}(\\operatorname{sign}
a_{ii})`: every isph system with a symmetric Laplacian, Dirichlet rows included)
and the preconditioner satisfies :math:`M^{-T} = S M^{-1} S` (none, jacobi, ic,
symmetric amg), it runs the sign-symmetric form of QMR, which needs neither
:math:`A^T` nor :math:`M^{-T}`: half the work per iteration, the shadow residual
starting at :math:`S r_0` instead of :math:`r_0` (the same iterates for
:math:`S = \\pm I`, and measured identical on isph's Dirichlet systems).  GMRES
preconditions on the right, so its Arnoldi residual is the true residual.
Stopping test: :math:`\\|r_k\\| \\le \\max(\\mathrm{rtol}\\,\\|b\\|, \\mathrm{atol})`.

``info`` is 0 (converged), the number of iterations (not converged) or negative
(breakdown, see ``BREAKDOWNS[-info - 1]``).  ``history`` holds
:math:`\\|r_k\\| / \\|b\\|` (:math:`\\|r_k\\|` if b = 0) from each method's own
recurrence: entry 0 is the initial residual, then one entry per iteration, so
``len(history) == iterations + 1``.  When the recurrence reports convergence the
true residual :math:`b - Ax` is checked; on residual drift or a breakdown the
method restarts from the current iterate (at most ``MAX_RESTARTS`` times) and
the last history entry becomes the true residual it restarts from.  The
returned `x` is always finite, and the best of the restart points when the
solve did not converge (a near breakdown can blow an iterate up to a residual
of 1e39 while it stays finite).  BiCG and the general QMR treat a Lanczos
scalar below its own round-off, |<x, y>| <= 4 sqrt(n) eps ||x|| ||y||, as a
breakdown.

References
----------
.. [1] R. Barrett et al., *Templates for the Solution of Linear Systems:
   Building Blocks for Iterative Methods*, SIAM (1994), §2.3 (CG, BiCG, QMR,
   CGS, BiCGSTAB).
.. [2] Y. Saad, *Iterative Methods for Sparse Linear Systems*, 2nd ed., SIAM
   (2003), Alg. 6.9 (restarted GMRES, Givens rotations), §9.3.2 (right
   preconditioning).
.. [3] L. Giraud, J. Langou, M. Rozloznik, "The loss of orthogonality in the
   Gram-Schmidt orthogonalization process", Comput. Math. Appl. 50 (2005)
   1069-1075 (classical Gram-Schmidt twice, used in GMRES).
"""

from __future__ import annotations

import math
import numbers
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..config import one_blas_thread
from ..errors import InputError
from ..registry import Registry
from .backends import BACKENDS, DEFAULT_BACKEND, Backend, get_backend
from .defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER
from .krylov import (
    BREAKDOWNS,
    MAX_RESTARTS,
    STAGNATED,
    bicg_steps,
    bicgstab_steps,
    cg_steps,
    cgs_steps,
    default_maxiter,
    gmres_steps,
    norm,
    qmr_steps,
    run,
)
from .operator import Operator
from .options import SolverOptions
from .preconditioners import PRECONDITIONERS, Preconditioner, as_square_csr
from .symmetry import is_symmetric
from .tolerance import resolve_rtol

__all__ = [
    "BREAKDOWNS",
    "MAX_RESTARTS",
    "SOLVERS",
    "STAGNATED",
    "ConvergenceWarning",
    "SolveResult",
    "check_arguments",
    "convergence_message",
    "default_maxiter",
    "is_symmetric",
    "rhs_scale",
    "safe_norm",
    "solve",
    "solve_scipy",
    "unscaled",
    "warn_unconverged",
]

SOLVERS: Registry[Callable[..., tuple]] = Registry("solver", argument="method")


class ConvergenceWarning(UserWarning):
    """A solve stopped without meeting its tolerance (see ``SolveResult.message``)."""


# --- registered methods: one signature, scipy's ------------------------------

_DOC = """{title}, [1]_ {ref}.

    Parameters
    ----------
    A : sparse matrix (CSR or convertible), shape (n, n)
    b : ndarray, shape (n,)
    x0 : ndarray, shape (n,), optional
        Initial guess (zeros by default).
    rtol, atol : float
        Stop when ``||b - A x|| <= max(rtol * ||b||, atol)``.
    maxiter : int, optional
        Iteration cap, ``default_maxiter(n)`` by default.
    M : Preconditioner or LinearOperator, optional
        Applies M^{{-1}}{transpose}.
    callback : callable, optional
        ``callback(xk)`` once per iteration.
    stagnation : int, optional
        Window of the stagnation test (off by default); see :func:`solve`.

    Returns
    -------
    x : ndarray
    info : int
        0 converged, > 0 iterations without convergence, < 0 breakdown
        (``STAGNATED``: stopped by the stagnation test).
    history : ndarray
        ``||r_k|| / ||b||``, initial residual first, one entry per iteration.
    """


def _method(name, steps, title, ref, transpose=False, options=(), symmetric_only=False):
    """Register the scipy-style front end of `steps` as `name`.

    `transpose`: the method multiplies by A^T; `options`: its extra keywords;
    `symmetric_only`: it refuses a non-symmetric A.
    """

    def method(
        A, b, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, M=None, callback=None,
        stagnation=None, **kwargs,
    ):  # fmt: skip
        unknown = set(kwargs) - set(options)
        if unknown:
            raise InputError(f"method={name!r} takes no option {sorted(unknown)[0]!r}")
        if symmetric_only and not (A.symmetric if isinstance(A, Operator) else is_symmetric(A)):
            raise InputError(
                f"method={name!r} needs a symmetric matrix and A is not symmetric; "
                "use method='qmr', 'gmres' or 'bicgstab'"
            )
        return run(
            steps, A, b, x0, rtol, atol, maxiter, M, callback, transpose, stagnation, **kwargs
        )

    method.options = tuple(options)
    method.__name__ = method.__qualname__ = name
    method.__doc__ = _DOC.format(
        title=title, ref=ref, transpose=" (and M^{-T} via rmatvec)" if transpose else ""
    )
    SOLVERS.add(name, method)
    return method


qmr = _method(
    "qmr", qmr_steps, "Quasi-minimal residual (QMR, no look-ahead)", "Fig. 2.8", transpose=True
)
cg = _method(
    "cg", cg_steps, "Conjugate gradients (symmetric A only)", "Fig. 2.5", symmetric_only=True
)
gmres = _method(
    "gmres",
    gmres_steps,
    "Restarted GMRES(restart=30), right-preconditioned; extra keyword `restart`",
    "and [2]_ Alg. 6.9",
    options=("restart",),
)
bicg = _method("bicg", bicg_steps, "Biconjugate gradients", "Fig. 2.7", transpose=True)
cgs = _method("cgs", cgs_steps, "Conjugate gradients squared", "Fig. 2.9")
bicgstab = _method("bicgstab", bicgstab_steps, "BiCGSTAB", "Fig. 2.10")


# --- the public entry point ----------------------------------------------------


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    x : ndarray
        The last (finite) iterate.
    converged : bool
        True iff the true residual meets ``max(rtol ||b||, atol)``.
    iterations : int
        Iterations done (summed over restarts).
    residual_norm : float
        True ``||b - A x|| / ||b||`` (``||b - A x||`` if b = 0).
    residuals : ndarray
        Recurrence history ``||r_k|| / ||b||``, ``iterations + 1`` entries.
    method, preconditioner, message : str
        The method and preconditioner that produced `x` (after a fallback: the
        link that did, ``"direct"`` for a sparse LU solve).
    timings : dict
        Seconds spent building the preconditioner (``"preconditioner"``) and
        iterating (``"solve"``).
    fallbacks : list of str
        The links of a :class:`~isph.poisson.fallback.FallbackChain` tried after
        the requested solve failed, in order (e.g. ``["gmres+ilu"]``); empty if
        the requested solve was kept.  The last one produced `x`.
    rtol : float or None
        The relative tolerance solved to (``rtol="auto"`` resolved).
    """

    x: np.ndarray
    converged: bool
    iterations: int
    residual_norm: float
    residuals: np.ndarray
    method: str
    preconditioner: str
    message: str
    timings: dict = field(default_factory=dict)
    fallbacks: list[str] = field(default_factory=list)
    rtol: float | None = None


def _vector(v: object, n: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise InputError(f"{name} must have shape ({n},) to match A; got shape {a.shape}")
    if not np.isfinite(a).all():
        i = int(np.argmax(~np.isfinite(a)))
        raise InputError(f"{name} contains a non-finite value (NaN or inf) at index {i}")
    return a


def _check_matrix(A: object) -> sp.csr_array | Operator:
    if isinstance(A, Operator):
        n, m = A.shape
        if n != m or n == 0:
            raise InputError(f"A must be a non-empty square operator; got shape {A.shape}")
        return A
    A = as_square_csr(A)
    bad = ~np.isfinite(A.data)
    if bad.any():
        k = int(np.argmax(bad))
        i = int(np.searchsorted(A.indptr, k, side="right") - 1)
        raise InputError(f"A contains a non-finite entry at A[{i}, {int(A.indices[k])}]")
    return A


def _check_settings(rtol, atol, maxiter, restart, callback, func, method, stagnation=None) -> None:
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, numbers.Real) and math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0; got {v!r}")
    if rtol >= 1:
        raise InputError(f"rtol must be < 1; got {rtol!r}")
    if rtol == 0 and atol == 0:
        raise InputError("rtol and atol cannot both be 0 (the tolerance would be 0)")
    for name, v in (("maxiter", maxiter), ("restart", restart), ("stagnation", stagnation)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1):
            raise InputError(f"{name} must be a positive integer or None; got {v!r}")
    if restart is not None and "restart" not in func.options:
        raise InputError(f"restart applies to method='gmres' only, not method={method!r}")
    if callback is not None and not callable(callback):
        raise InputError(f"callback must be callable; got {type(callback).__name__}")


def convergence_message(info: int, iterations: int, residual: float, converged: bool) -> str:
    if converged:
        return f"converged in {iterations} iterations (relative residual {residual:.3e})"
    if info == STAGNATED:
        return (
            f"stagnated after {iterations} iterations: {BREAKDOWNS[-info - 1]} "
            f"(relative residual {residual:.3e})"
        )
    if info < 0:
        return (
            f"breakdown after {iterations} iterations: {BREAKDOWNS[-info - 1]} "
            f"(relative residual {residual:.3e}, {MAX_RESTARTS} restarts tried)"
        )
    return f"not converged after {iterations} iterations (relative residual {residual:.3e})"


def solve(
    A: object,
    b: object,
    *,
    method: str = DEFAULT_METHOD,
    preconditioner: str | Preconditioner = DEFAULT_PRECONDITIONER,
    x0: object = None,
    rtol: float | str = 1e-8,
    atol: float = 0.0,
    maxiter: int | None = None,
    callback: Callable[[np.ndarray], object] | None = None,
    restart: int | None = None,
    stagnation: int | None = None,
    backend: str = DEFAULT_BACKEND,
    options: Mapping[str, object] | None = None,
    error: float | None = None,
) -> SolveResult:
    """Solve A x = b with a registered Krylov method and preconditioner.

    Parameters
    ----------
    A : sparse matrix (CSR or convertible), dense array or Operator, shape (n, n)
        An :class:`~isph.poisson.operator.Operator` is applied without a matrix
        (named preconditioners are built from its ``approximation()``; a backend
        that cannot apply it gets it assembled).
    b : array_like, shape (n,)
    method : str
        A name in the backend's methods (``SOLVERS`` for scipy): qmr (default),
        cg, gmres, bicg, cgs, bicgstab.
    preconditioner : str or Preconditioner
        A name in the backend's preconditioners (``PRECONDITIONERS`` for scipy;
        built here, timed) or a prebuilt one (isph backend only).
    x0 : array_like, shape (n,), optional
    rtol, atol : float
        Converged when ``||b - A x|| <= max(rtol ||b||, atol)``.  ``rtol="auto"``
        takes the tolerance that keeps the algebraic error below an estimated
        relative discretisation error `error` (:mod:`isph.poisson.tolerance`).
    maxiter : int, optional
        Default ``default_maxiter(n) = min(max(10 n, 100), 20000)``.
    callback : callable, optional
        ``callback(xk)`` once per iteration.
    restart : int, optional
        GMRES restart length (30 by default); gmres only.
    stagnation : int, optional
        Stop early (``converged=False``, "stagnated" in the message) when, at
        the rate the best residual fell over the last `stagnation` iterations,
        the tolerance would not be reached within maxiter.  Off by default: a
        solve that stalls for a while and then converges is not cut short
        unless asked (the fallback chain asks, since it has a remedy).  Both
        backends apply the same test (:class:`~isph.poisson.krylov.StagnationTest`).
    backend : str
        A name in :data:`isph.poisson.backends.BACKENDS`: ``"isph"`` (isph's
        own methods, the default) or ``"petsc"`` (PETSc's KSP, see
        :mod:`isph.poisson.petsc`; under ``mpiexec`` the rows are spread over
        the ranks and every rank gets the whole solution).
    options : mapping, optional
        PETSc options database entries (``{"pc_hypre_boomeramg_strong_threshold":
        0.5}``); petsc backend only.
    error : float, optional
        The estimated relative discretisation error, for ``rtol="auto"`` (required then).

    Returns
    -------
    SolveResult
        Non-convergence is reported (``converged=False``, ``message``) and
        warned about with :class:`ConvergenceWarning`, never raised.

    Notes
    -----
    BLAS runs on one thread during the solve.  b = 0 returns x = 0 at once.
    A b (or an A) whose entries lie outside [2^-200, 2^200] is solved as
    b / 2^k (A / 2^j, and x0, atol likewise), an exact scaling, and x is scaled
    back: the norms of the stopping test would otherwise overflow (||b|| = inf:
    every x "converged") or underflow (||b|| = 0: x = 0 returned for a non-zero
    b; Lanczos scalars of A ~ 1e-200 underflow to 0: a false breakdown).  The
    scaling is done here, before the backend runs, so PETSc's norms are as safe.
    See the module docstring for the methods, the history and the references.
    """
    engine = get_backend(backend)
    engine.check(method, preconditioner, options)
    pc_name = _preconditioner_name(preconditioner, engine)
    rtol = resolve_rtol(rtol, error, _rows(A))
    A, b, x0 = check_arguments(
        A, b, x0, method=method, rtol=rtol, atol=atol, maxiter=maxiter, callback=callback,
        restart=restart, stagnation=stagnation, backend=backend,
    )  # fmt: skip
    n = A.shape[0]
    prebuilt = not isinstance(preconditioner, str)
    if prebuilt and preconditioner.shape != (n, n):
        raise InputError(f"preconditioner has shape {preconditioner.shape}, A has {(n, n)}")
    if not b.any():
        return SolveResult(
            np.zeros(n),
            True,
            0,
            0.0,
            np.zeros(1),
            method,
            pc_name,
            "b = 0: x = 0 is the solution",
            {"preconditioner": 0.0, "solve": 0.0},
            rtol=rtol,
        )
    if isinstance(A, Operator) and not engine.takes_operators:
        A = A.tocsr()  # assembled for a backend that needs the matrix
    a = 1.0 if isinstance(A, Operator) else rhs_scale(A.data)  # A / a x = b / a: the same x
    if a != 1.0:
        A = sp.csr_array((A.data / a, A.indices, A.indptr), shape=A.shape)
        if prebuilt:  # a prebuilt M^{-1} approximates A^{-1}: (A / a)^{-1} = a A^{-1}
            preconditioner = _ScaledPreconditioner(preconditioner, a)
    sb = rhs_scale(b)
    scale = sb / a  # A / a y = b / sb with x = scale y
    if sb != 1.0 or a != 1.0:
        b = b / sb
        x0 = None if x0 is None else x0 / scale
        atol = atol / sb
        callback = _scaled_callback(callback, scale)
    settings = SolverOptions(method=method, preconditioner=pc_name, rtol=rtol, atol=atol,
                             maxiter=maxiter, backend=backend, options=options,
                             restart=restart, stagnation=stagnation)  # fmt: skip
    result = engine.solve(A, b, settings, x0=x0, callback=callback,
                          prebuilt=preconditioner if prebuilt else None)  # fmt: skip
    if scale != 1.0:
        result.x = unscaled(result.x, scale)
    result.rtol = rtol
    return warn_unconverged(result, stacklevel=3)


def _rows(A: object) -> int:
    """The number of rows of a matrix argument (0 if it has no shape: the checks say why)."""
    shape = getattr(A, "shape", None)
    if shape is None:
        shape = np.shape(A)
    return int(shape[0]) if len(shape) else 0


def _preconditioner_name(preconditioner: object, engine: Backend) -> str:
    """The name of a preconditioner argument, or the InputError for one `engine` cannot take."""
    if isinstance(preconditioner, str):
        return preconditioner
    if (
        engine.prebuilt_preconditioners
        and hasattr(preconditioner, "matvec")
        and hasattr(preconditioner, "rmatvec")
    ):
        return getattr(preconditioner, "name", type(preconditioner).__name__)
    raise InputError(
        f"preconditioner must be a name in backend {engine.name!r}'s preconditioners"
        + (" or a Preconditioner" if engine.prebuilt_preconditioners else "")
        + f"; got {type(preconditioner).__name__}"
    )


def warn_unconverged(result: SolveResult, stacklevel: int = 2) -> SolveResult:
    """Warn with :class:`ConvergenceWarning` if `result` missed its tolerance; return it."""
    if not result.converged:
        warnings.warn(
            f"method={result.method!r}, preconditioner={result.preconditioner!r}: {result.message}",
            ConvergenceWarning,
            stacklevel=stacklevel,
        )
    return result


def solve_scipy(
    A: sp.csr_array,
    b: np.ndarray,
    settings: SolverOptions,
    *,
    x0: np.ndarray | None,
    callback: Callable[[np.ndarray], object] | None,
    prebuilt: Preconditioner | None = None,
) -> SolveResult:
    """The isph backend of :func:`solve` (arguments checked and scaled there, b != 0):
    isph's method ``settings.method`` preconditioned by `prebuilt`, or else by
    ``settings.preconditioner`` built from A here (the PETSc options are empty)."""
    method = settings.method
    func = SOLVERS.get(method)
    build = PRECONDITIONERS.get(settings.preconditioner) if prebuilt is None else None
    pc_name = settings.preconditioner
    if prebuilt is not None:
        pc_name = getattr(prebuilt, "name", type(prebuilt).__name__)
    kwargs = {} if settings.restart is None else {"restart": int(settings.restart)}
    with one_blas_thread():
        t0 = time.perf_counter()
        M = prebuilt
        if build is not None:  # a name: built from A (an operator's approximation of it)
            M = build(A.approximation() if isinstance(A, Operator) else A)
        t1 = time.perf_counter()
        x, info, history = func(
            A, b, x0, rtol=settings.rtol, atol=settings.atol, maxiter=settings.maxiter, M=M,
            callback=callback, stagnation=settings.stagnation, **kwargs,
        )  # fmt: skip
        t2 = time.perf_counter()
    # the driver ends on the true residual of the x it returns (history[-1] = ||b - A x||
    # / ||b||) and reports convergence on it (info 0): no product to recompute it
    converged = info == 0
    iterations = len(history) - 1
    return SolveResult(
        x,
        converged,
        iterations,
        float(history[-1]),
        np.asarray(history),
        method,
        pc_name,
        convergence_message(info, iterations, float(history[-1]), converged),
        {"preconditioner": t1 - t0, "solve": t2 - t1},
    )


def check_arguments(
    A: object,
    b: object,
    x0: object = None,
    *,
    method: str = "qmr",
    rtol: float = 1e-8,
    atol: float = 0.0,
    maxiter: int | None = None,
    callback: Callable | None = None,
    restart: int | None = None,
    stagnation: int | None = None,
    backend: str = DEFAULT_BACKEND,
) -> tuple[sp.csr_array, np.ndarray, np.ndarray | None]:
    """The checks of :func:`solve`: (A as canonical CSR, b, x0) or an InputError
    naming the argument (`method` is looked up in `backend`'s methods)."""
    func = BACKENDS.get(backend).methods.get(method)
    A = _check_matrix(A)
    n = A.shape[0]
    b = _vector(b, n, "b")
    x0 = None if x0 is None else _vector(x0, n, "x0")
    _check_settings(rtol, atol, maxiter, restart, callback, func, method, stagnation)
    return A, b, x0


#: |b| range solved as given; outside it b is scaled by a power of two (see solve)
_SAFE_EXPONENT = 200


def rhs_scale(b: np.ndarray) -> float:
    """1.0, or the power of two 2^k near max|b| when max|b| lies outside [2^-200, 2^200]
    (b: a vector or the data of a matrix; 1.0 if it is empty or all zero).

    Dividing by a power of two is exact (no rounding), so the scaled solve is the
    same computation, free of the overflow of ||b||^2 (max|b| > ~1e154) and its
    underflow (max|b| < ~1e-154).
    """
    big = float(np.abs(b).max()) if b.size else 0.0
    k = math.frexp(big)[1]
    return 1.0 if abs(k) <= _SAFE_EXPONENT else math.ldexp(1.0, k)


def safe_norm(v: np.ndarray) -> float:
    """||v||_2 without the overflow or underflow of ||v||^2 (an exact power-of-two scaling)."""
    s = rhs_scale(v)
    return s * norm(v / s) if s != 1.0 else norm(v)


class _ScaledPreconditioner(Preconditioner):
    """``a M^{-1}``: a prebuilt preconditioner of A, for the scaled matrix A / a."""

    def __init__(self, M, a: float) -> None:
        super().__init__(getattr(M, "name", type(M).__name__), M.shape[0], False)
        self.M, self.a = M, a

    def matvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        out[:] = np.ravel(self.M.matvec(r)) * self.a
        return out

    def rmatvec_into(self, r: np.ndarray, out: np.ndarray) -> np.ndarray:
        out[:] = np.ravel(self.M.rmatvec(r)) * self.a
        return out


def _scaled_callback(callback, scale: float):
    if callback is None:
        return None
    return lambda xk: callback(xk * scale)


def unscaled(x: np.ndarray, scale: float) -> np.ndarray:
    with np.errstate(over="ignore"):
        out = x * scale
    if not np.isfinite(out).all():
        raise InputError(
            f"b: the solution overflows float64 (b is scaled by 2^{math.frexp(scale)[1] - 1}); "
            "rescale the problem"
        )
    return out
