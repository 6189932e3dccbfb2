"""Krylov solvers for the pressure Poisson system: qmr (default), cg, gmres, bicg, cgs, bicgstab.

Every method has scipy's signature ::

    f(A, b, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, M=None, callback=None)
        -> (x, info, history)

`M` applies :math:`M^{-1}` (a :class:`~isph.poisson.preconditioners.Preconditioner`,
any object with ``matvec``/``rmatvec``, or None).  QMR takes `M` as its left
preconditioner :math:`M_1` (:math:`M_2 = I`), which hides scipy's ``M1``/``M2``
split; GMRES preconditions on the right, so its Arnoldi residual is the true
residual.  Stopping test: :math:`\\|r_k\\| \\le \\max(\\mathrm{rtol}\\,\\|b\\|, \\mathrm{atol})`.

``info`` is 0 (converged), the number of iterations (not converged) or negative
(breakdown, see ``BREAKDOWNS[-info - 1]``).  ``history`` holds
:math:`\\|r_k\\| / \\|b\\|` (:math:`\\|r_k\\|` if b = 0) from each method's own
recurrence: entry 0 is the initial residual, then one entry per iteration, so
``len(history) == iterations + 1``.  When the recurrence reports convergence the
true residual :math:`b - Ax` is checked; on residual drift or a breakdown the
method restarts from the current iterate (at most ``MAX_RESTARTS`` times) and
the last history entry becomes the true residual it restarts from.  The
returned `x` is always finite.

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
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numba import njit
from scipy.linalg.blas import dgemv
from threadpoolctl import threadpool_limits

from ..errors import InputError
from ..registry import Registry
from .preconditioners import PRECONDITIONERS, Preconditioner, as_square_csr, is_symmetric

__all__ = [
    "BREAKDOWNS",
    "MAX_RESTARTS",
    "SOLVERS",
    "ConvergenceWarning",
    "SolveResult",
    "default_maxiter",
    "is_symmetric",
    "solve",
]

SOLVERS: Registry[Callable[..., tuple]] = Registry("solver", argument="method")

#: restarts from the current iterate after residual drift or a breakdown
MAX_RESTARTS = 3
#: breakdown reasons; a method returning ``info = -k`` broke down for ``BREAKDOWNS[k - 1]``
BREAKDOWNS = (
    "a recurrence scalar vanished or overflowed (rho, delta, epsilon, beta or <p, Ap> = 0)",
    "omega = 0 (BiCGSTAB stabilisation step failed)",
    "the iterate became non-finite; the run's finite starting iterate is returned",
    "the Hessenberg matrix is singular (GMRES)",
)
_CONVERGED, _MAXITER = 0, 1


class ConvergenceWarning(UserWarning):
    """A solve stopped without meeting its tolerance (see ``SolveResult.message``)."""


def default_maxiter(n: int) -> int:
    """Default iteration cap: ``min(max(10 n, 100), 20000)``."""
    return min(max(10 * n, 100), 20_000)


# --- kernels: one pass over memory each, no temporaries ------------------------


@njit(cache=True)
def _csr_matvec(indptr, indices, data, x, out, beta):  # pragma: no cover - numba
    """out = A x + beta * out (out is not read when beta == 0).

    Indices are cast to unsigned so that numba drops its negative-index
    wrap-around test: 1.5x faster, on par with scipy's C++ ``csr_matvec``.
    """
    for i in range(indptr.size - 1):
        s = 0.0
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s += data[k] * x[np.uint64(indices[k])]
        out[i] = s + beta * out[i] if beta != 0.0 else s
    return out


@njit(cache=True)
def _axpby(a, x, b, y):  # pragma: no cover - numba
    """y = a x + b y; returns y . y (fuses the residual norm into the update)."""
    ss = 0.0
    for i in range(y.size):
        v = a * x[i] + b * y[i]
        y[i] = v
        ss += v * v
    return ss


def _dot(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.dot(x, y))


def _norm(x: np.ndarray) -> float:
    return math.sqrt(np.dot(x, x))


def _advance(mon, x, r, alpha, p, q) -> int | None:
    """x += alpha p, r -= alpha q (q = A p), record ||r||: the shared end of an iteration."""
    _axpby(alpha, p, 1.0, x)
    return mon.step(math.sqrt(_axpby(-alpha, q, 1.0, r)))


def _bad(v: float) -> bool:
    """A recurrence scalar that would break the method (zero, NaN or inf)."""
    return v == 0.0 or not math.isfinite(v)


class _Operator:
    """A CSR matrix with ``matvec(x, out, beta)``: out = A x + beta out, in place."""

    def __init__(self, A: sp.csr_array) -> None:
        self.indptr, self.indices, self.data = A.indptr, A.indices, A.data

    def __call__(self, x: np.ndarray, out: np.ndarray, beta: float = 0.0) -> np.ndarray:
        return _csr_matvec(self.indptr, self.indices, self.data, x, out, beta)


def _copy_into(r: np.ndarray, out: np.ndarray) -> np.ndarray:
    np.copyto(out, r)
    return out


def _preconditioner(M: object) -> tuple[Callable, Callable]:
    """``(apply, apply_t)`` writing M^{-1} r and M^{-T} r into `out`, for any kind of M."""
    if M is None:
        return _copy_into, _copy_into
    if isinstance(M, Preconditioner):
        return M.matvec_into, M.rmatvec_into

    def apply(r, out):
        out[:] = np.ravel(M.matvec(r))
        return out

    def apply_t(r, out):
        out[:] = np.ravel(M.rmatvec(r))
        return out

    return apply, apply_t


class _Monitor:
    """Counts iterations, records the residual history, calls the callback, decides stop."""

    def __init__(self, x, scale, tol, maxiter, callback) -> None:
        self.x, self.scale, self.tol, self.maxiter = x, scale, tol, maxiter
        self.callback = callback
        self.history: list[float] = []

    @property
    def iterations(self) -> int:
        return len(self.history) - 1

    def start(self, rnorm: float) -> None:
        """A (re)start from a true residual: the first entry, or a replacement of the last."""
        if self.history:
            self.history[-1] = rnorm / self.scale
        else:
            self.history.append(rnorm / self.scale)

    def step(self, rnorm: float, xk: np.ndarray | None = None) -> int | None:
        """End of an iteration with residual norm `rnorm`: None to go on, else a status."""
        if not math.isfinite(rnorm):
            return -3
        self.history.append(rnorm / self.scale)
        if self.callback is not None:
            self.callback(self.x if xk is None else xk)
        if rnorm <= self.tol:
            return _CONVERGED
        if self.iterations >= self.maxiter:
            return _MAXITER
        return None


def _run(steps, A, b, x0, rtol, atol, maxiter, M, callback, transpose=False, **options):
    """Shared driver: set-up, true-residual checks, restarts, finite-iterate guard."""
    A = as_square_csr(A)
    n = A.shape[0]
    b = np.ascontiguousarray(b, dtype=np.float64).ravel()
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=np.float64).ravel()
    if b.shape != (n,) or x.shape != (n,):
        raise InputError(f"b and x0 must have shape ({n},) to match A; got {b.shape}, {x.shape}")
    maxiter = default_maxiter(n) if maxiter is None else int(maxiter)
    op = _Operator(A)
    op_t = _Operator(A.T.tocsr()) if transpose else None  # fast CSR product with A^T
    apply, apply_t = _preconditioner(M)
    bnorm = _norm(b)
    tol = max(rtol * bnorm, atol)
    mon = _Monitor(x, bnorm if bnorm > 0 else 1.0, tol, maxiter, callback)
    status, runs = None, 0
    while True:
        r = b - A @ x
        rnorm = _norm(r)
        mon.start(rnorm)
        if rnorm <= tol:
            return x, 0, np.array(mon.history)
        if mon.iterations >= maxiter or runs > MAX_RESTARTS:
            info = status if status is not None and status < 0 else max(mon.iterations, 1)
            return x, info, np.array(mon.history)
        safe = x.copy()
        status = steps(op, op_t, b, x, r, apply, apply_t, mon, **options)
        runs += 1
        if not np.isfinite(x).all():
            x[:] = safe
            status = -3


# --- the methods: Templates [1] figures, M2 = I, preallocated vectors ----------
# Direction vectors start at zero with a zero coefficient, so the first
# iteration needs no branch of its own (p = z + 0 * 0 = z).


def _zeros(x: np.ndarray, k: int) -> list[np.ndarray]:
    return [np.zeros_like(x) for _ in range(k)]


def _cg_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned CG, [1] Fig. 2.5."""
    z, p, q = _zeros(x, 3)
    rho_prev = math.inf
    while True:
        rho = _dot(r, apply(r, z))
        if _bad(rho):
            return -1
        _axpby(1.0, z, rho / rho_prev, p)  # p = z + beta p
        pq = _dot(p, op(p, q))
        if _bad(pq):
            return -1
        status = _advance(mon, x, r, rho / pq, p, q)
        if status is not None:
            return status
        rho_prev = rho


def _bicg_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned BiCG, [1] Fig. 2.7, shadow residual r~ = r0."""
    rt = r.copy()
    z, zt, p, pt, q, qt = _zeros(x, 6)
    rho_prev = math.inf
    while True:
        apply_t(rt, zt)
        rho = _dot(apply(r, z), rt)
        if _bad(rho):
            return -1
        beta = rho / rho_prev
        _axpby(1.0, z, beta, p)
        _axpby(1.0, zt, beta, pt)
        op(p, q)
        ptq = _dot(pt, q)
        if _bad(ptq):
            return -1
        alpha = rho / ptq
        _axpby(-alpha, op_t(pt, qt), 1.0, rt)
        status = _advance(mon, x, r, alpha, p, q)
        if status is not None:
            return status
        rho_prev = rho


def _cgs_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned CGS, [1] Fig. 2.9."""
    rt = r.copy()
    u, p, q, ph, vh = _zeros(x, 5)
    rho_prev = math.inf
    while True:
        rho = _dot(rt, r)
        if _bad(rho):
            return -1
        beta = rho / rho_prev
        np.copyto(u, r)
        _axpby(beta, q, 1.0, u)  # u = r + beta q
        _axpby(1.0, q, beta, p)  # p = u + beta (q + beta p)
        _axpby(1.0, u, beta, p)
        s = _dot(rt, op(apply(p, ph), vh))  # vh = A M^{-1} p
        if _bad(s):
            return -1
        alpha = rho / s
        np.copyto(q, u)
        _axpby(-alpha, vh, 1.0, q)  # q = u - alpha vh
        u += q
        op(apply(u, ph), vh)  # uh = M^{-1} (u + q), qh = A uh
        status = _advance(mon, x, r, alpha, ph, vh)
        if status is not None:
            return status
        rho_prev = rho


def _bicgstab_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned BiCGSTAB, [1] Fig. 2.10; s overwrites r."""
    rt = r.copy()
    p, ph, v, sh, t = _zeros(x, 5)
    rho_prev, alpha, omega = math.inf, 0.0, 1.0
    while True:
        rho = _dot(rt, r)
        if _bad(rho):
            return -1
        beta = (rho / rho_prev) * (alpha / omega)
        _axpby(-omega, v, 1.0, p)
        _axpby(1.0, r, beta, p)  # p = r + beta (p - omega v)
        rtv = _dot(rt, op(apply(p, ph), v))
        if _bad(rtv):
            return -1
        alpha = rho / rtv
        snorm = math.sqrt(_axpby(-alpha, v, 1.0, r))  # r <- s
        if snorm <= mon.tol:  # converged at the half step
            _axpby(alpha, ph, 1.0, x)
            return mon.step(snorm)
        tt = _dot(t, op(apply(r, sh), t))
        if _bad(tt):
            return -2
        omega = _dot(t, r) / tt
        _axpby(alpha, ph, 1.0, x)
        status = _advance(mon, x, r, omega, sh, t)
        if status is not None:
            return status
        if _bad(omega):
            return -2
        rho_prev = rho


@njit(cache=True)
def _qmr_update(eta, c, p, pt, d, s, x, r):  # pragma: no cover - numba
    """d = eta p + c d, s = eta p~ + c s, x += d, r -= s in one pass; returns r . r."""
    ss = 0.0
    for i in range(x.size):
        di = eta * p[i] + c * d[i]
        si = eta * pt[i] + c * s[i]
        d[i] = di
        s[i] = si
        x[i] += di
        ri = r[i] - si
        r[i] = ri
        ss += ri * ri
    return ss


def _qmr_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned QMR without look-ahead, [1] Fig. 2.8 with M1 = M, M2 = I.

    The scalings v = v~/rho, y = y/rho, w = z = w~/xi are folded into the
    coefficients of the updates that use them (no extra vector passes).  The
    residual r is updated explicitly (r -= s, s = A d), so its norm is the history.
    """
    vt, y, wt, zt, p, q, pt, d, s = _zeros(x, 9)
    np.copyto(vt, r)
    rho = _norm(apply(vt, y))
    np.copyto(wt, r)
    xi = _norm(wt)
    gamma, eta, theta, eps = 1.0, -1.0, 0.0, math.inf
    while True:
        if _bad(rho) or _bad(xi):
            return -1
        delta = _dot(wt, y) / (rho * xi)
        if _bad(delta):
            return -1
        apply_t(wt, zt)  # z~ = M^{-T} z, unscaled by 1/xi
        _axpby(1.0 / rho, y, -xi * delta / eps, p)  # p = y~ - (xi delta / eps) p
        _axpby(1.0 / xi, zt, -rho * delta / eps, q)  # q = z~ - (rho delta / eps) q
        eps = _dot(q, op(p, pt))
        if _bad(eps):
            return -1
        beta = eps / delta
        if _bad(beta):
            return -1
        _axpby(1.0, pt, -beta / rho, vt)  # v~ = p~ - beta v
        rho_prev, rho = rho, _norm(apply(vt, y))
        op_t(q, wt, -beta / xi)  # w~ = A^T q - beta w
        xi = _norm(wt)
        gamma_prev = gamma
        theta_prev, theta = theta, rho / (gamma_prev * abs(beta))
        gamma = 1.0 / math.sqrt(1.0 + theta * theta)
        if _bad(gamma):
            return -1
        eta = -eta * rho_prev * gamma * gamma / (beta * gamma_prev * gamma_prev)
        rr = _qmr_update(eta, (theta_prev * gamma) ** 2, p, pt, d, s, x, r)
        status = mon.step(math.sqrt(rr))
        if status is not None:
            return status


def _gmres_steps(op, op_t, b, x, r, apply, apply_t, mon, restart=30):
    """Right-preconditioned restarted GMRES(m), [2] Alg. 6.9 with CGS2 [3].

    Each Arnoldi step is one iteration; :math:`|g_{j+1}|` after the Givens
    rotations is the true residual norm of the current iterate.
    """
    n, m = x.size, max(1, min(restart, x.size))
    V = np.zeros((n, m + 1), order="F")  # Krylov basis, columns contiguous
    H = np.zeros((m + 1, m))
    cs, sn, g = np.zeros(m), np.zeros(m), np.zeros(m + 1)
    z = np.empty(n)

    def correction(k):  # M^{-1} V_k y_k, y_k from the rotated Hessenberg system
        yk = scipy.linalg.solve_triangular(H[:k, :k], g[:k])
        return apply(V[:, :k] @ yk, z)

    while True:
        beta = _norm(r)
        if beta == 0.0:
            return _CONVERGED
        np.multiply(r, 1.0 / beta, out=V[:, 0])
        g[:] = 0.0
        g[0] = beta
        status, k = None, 0
        for j in range(m):
            w = V[:, j + 1]
            op(apply(V[:, j], z), w)
            basis = V[:, : j + 1]
            h = np.zeros(j + 1)
            for _ in range(2):  # classical Gram-Schmidt, twice
                hc = dgemv(1.0, basis, w, trans=1)
                dgemv(-1.0, basis, hc, beta=1.0, y=w, overwrite_y=True)
                h += hc
            hn = _norm(w)
            if not (math.isfinite(hn) and np.isfinite(h).all()):
                return -3
            if hn > 0.0:
                w *= 1.0 / hn
            H[: j + 1, j], H[j + 1, j] = h, hn
            for i in range(j):  # previous rotations on the new column
                H[i, j], H[i + 1, j] = (
                    cs[i] * H[i, j] + sn[i] * H[i + 1, j],
                    -sn[i] * H[i, j] + cs[i] * H[i + 1, j],
                )
            denom = math.hypot(H[j, j], hn)
            if denom == 0.0:
                return -4
            cs[j], sn[j] = H[j, j] / denom, hn / denom
            H[j, j], H[j + 1, j] = denom, 0.0
            g[j + 1], g[j] = -sn[j] * g[j], cs[j] * g[j]
            k = j + 1
            xk = x + correction(k) if mon.callback is not None else None
            status = mon.step(abs(g[k]), xk)
            if status is not None or hn == 0.0:  # hn == 0: the Krylov space is invariant
                break
        x += correction(k)
        if status is not None:
            return status
        r[:] = b
        op(x, r, -1.0)  # A x - b
        r *= -1.0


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

    Returns
    -------
    x : ndarray
    info : int
        0 converged, > 0 iterations without convergence, < 0 breakdown.
    history : ndarray
        ``||r_k|| / ||b||``, initial residual first, one entry per iteration.
    """


def _method(name, steps, title, ref, transpose=False, options=(), symmetric_only=False):
    """Register the scipy-style front end of `steps` as `name`.

    `transpose`: the method multiplies by A^T; `options`: its extra keywords;
    `symmetric_only`: it refuses a non-symmetric A.
    """

    def method(
        A, b, x0=None, *, rtol=1e-5, atol=0.0, maxiter=None, M=None, callback=None, **kwargs
    ):
        unknown = set(kwargs) - set(options)
        if unknown:
            raise InputError(f"method={name!r} takes no option {sorted(unknown)[0]!r}")
        if symmetric_only and not is_symmetric(A):
            raise InputError(
                f"method={name!r} needs a symmetric matrix and A is not symmetric; "
                "use method='qmr', 'gmres' or 'bicgstab'"
            )
        return _run(steps, A, b, x0, rtol, atol, maxiter, M, callback, transpose, **kwargs)

    method.options = tuple(options)
    method.__name__ = method.__qualname__ = name
    method.__doc__ = _DOC.format(
        title=title, ref=ref, transpose=" (and M^{-T} via rmatvec)" if transpose else ""
    )
    SOLVERS.add(name, method)
    return method


qmr = _method(
    "qmr", _qmr_steps, "Quasi-minimal residual (QMR, no look-ahead)", "Fig. 2.8", transpose=True
)
cg = _method(
    "cg", _cg_steps, "Conjugate gradients (symmetric A only)", "Fig. 2.5", symmetric_only=True
)
gmres = _method(
    "gmres",
    _gmres_steps,
    "Restarted GMRES(restart=30), right-preconditioned; extra keyword `restart`",
    "and [2]_ Alg. 6.9",
    options=("restart",),
)
bicg = _method("bicg", _bicg_steps, "Biconjugate gradients", "Fig. 2.7", transpose=True)
cgs = _method("cgs", _cgs_steps, "Conjugate gradients squared", "Fig. 2.9")
bicgstab = _method("bicgstab", _bicgstab_steps, "BiCGSTAB", "Fig. 2.10")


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
    timings : dict
        Seconds spent building the preconditioner (``"preconditioner"``) and
        iterating (``"solve"``).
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


def _vector(v: object, n: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise InputError(f"{name} must have shape ({n},) to match A; got shape {a.shape}")
    if not np.isfinite(a).all():
        i = int(np.argmax(~np.isfinite(a)))
        raise InputError(f"{name} contains a non-finite value (NaN or inf) at index {i}")
    return a


def _check_matrix(A: object) -> sp.csr_array:
    A = as_square_csr(A)
    bad = ~np.isfinite(A.data)
    if bad.any():
        k = int(np.argmax(bad))
        i = int(np.searchsorted(A.indptr, k, side="right") - 1)
        raise InputError(f"A contains a non-finite entry at A[{i}, {int(A.indices[k])}]")
    return A


def _check_settings(rtol, atol, maxiter, restart, callback, func, method) -> None:
    for name, v in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, numbers.Real) and math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0; got {v!r}")
    if rtol >= 1:
        raise InputError(f"rtol must be < 1; got {rtol!r}")
    if rtol == 0 and atol == 0:
        raise InputError("rtol and atol cannot both be 0 (the tolerance would be 0)")
    for name, v in (("maxiter", maxiter), ("restart", restart)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1):
            raise InputError(f"{name} must be a positive integer or None; got {v!r}")
    if restart is not None and "restart" not in func.options:
        raise InputError(f"restart applies to method='gmres' only, not method={method!r}")
    if callback is not None and not callable(callback):
        raise InputError(f"callback must be callable; got {type(callback).__name__}")


def _message(info: int, iterations: int, residual: float, converged: bool) -> str:
    if converged:
        return f"converged in {iterations} iterations (relative residual {residual:.3e})"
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
    method: str = "qmr",
    preconditioner: str | Preconditioner = "jacobi",
    x0: object = None,
    rtol: float = 1e-8,
    atol: float = 0.0,
    maxiter: int | None = None,
    callback: Callable[[np.ndarray], object] | None = None,
    restart: int | None = None,
) -> SolveResult:
    """Solve A x = b with a registered Krylov method and preconditioner.

    Parameters
    ----------
    A : sparse matrix (CSR or convertible) or dense array, shape (n, n)
    b : array_like, shape (n,)
    method : str
        A name in ``SOLVERS``: qmr (default), cg, gmres, bicg, cgs, bicgstab.
    preconditioner : str or Preconditioner
        A name in ``PRECONDITIONERS`` (built here, timed) or a prebuilt one.
    x0 : array_like, shape (n,), optional
    rtol, atol : float
        Converged when ``||b - A x|| <= max(rtol ||b||, atol)``.
    maxiter : int, optional
        Default ``default_maxiter(n) = min(max(10 n, 100), 20000)``.
    callback : callable, optional
        ``callback(xk)`` once per iteration.
    restart : int, optional
        GMRES restart length (30 by default); gmres only.

    Returns
    -------
    SolveResult
        Non-convergence is reported (``converged=False``, ``message``) and
        warned about with :class:`ConvergenceWarning`, never raised.

    Notes
    -----
    BLAS runs on one thread during the solve.  b = 0 returns x = 0 at once.
    See the module docstring for the methods, the history and the references.
    """
    func = SOLVERS.get(method)
    if isinstance(preconditioner, str):
        build, pc_name = PRECONDITIONERS.get(preconditioner), preconditioner
    elif hasattr(preconditioner, "matvec") and hasattr(preconditioner, "rmatvec"):
        build, pc_name = None, getattr(preconditioner, "name", type(preconditioner).__name__)
    else:
        raise InputError(
            "preconditioner must be a name in PRECONDITIONERS or a Preconditioner; "
            f"got {type(preconditioner).__name__}"
        )
    A = _check_matrix(A)
    n = A.shape[0]
    b = _vector(b, n, "b")
    x0 = None if x0 is None else _vector(x0, n, "x0")
    _check_settings(rtol, atol, maxiter, restart, callback, func, method)
    if build is None and preconditioner.shape != (n, n):
        raise InputError(f"preconditioner has shape {preconditioner.shape}, A has {(n, n)}")
    timings = {"preconditioner": 0.0, "solve": 0.0}
    bnorm = _norm(b)
    if bnorm == 0.0:
        return SolveResult(
            np.zeros(n),
            True,
            0,
            0.0,
            np.zeros(1),
            method,
            pc_name,
            "b = 0: x = 0 is the solution",
            timings,
        )
    options = {} if restart is None else {"restart": int(restart)}
    with threadpool_limits(1):
        t0 = time.perf_counter()
        M = build(A) if build is not None else preconditioner
        t1 = time.perf_counter()
        x, info, history = func(
            A, b, x0, rtol=rtol, atol=atol, maxiter=maxiter, M=M, callback=callback, **options
        )
        t2 = time.perf_counter()
    timings.update(preconditioner=t1 - t0, solve=t2 - t1)
    rnorm = _norm(b - A @ x)
    converged = bool(rnorm <= max(rtol * bnorm, atol))
    iterations = len(history) - 1
    message = _message(info, iterations, rnorm / bnorm, converged)
    if not converged:
        warnings.warn(
            f"method={method!r}, preconditioner={pc_name!r}: {message}",
            ConvergenceWarning,
            stacklevel=2,
        )
    return SolveResult(
        x,
        converged,
        iterations,
        rnorm / bnorm,
        np.asarray(history),
        method,
        pc_name,
        message,
        timings,
    )
