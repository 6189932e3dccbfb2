"""Krylov recurrences behind :mod:`isph.poisson.solvers`.

Each ``*_steps`` function implements one method's recurrence from Barrett et
al., *Templates* (SIAM 1994) (GMRES: Saad 2003, Alg. 6.9) on preallocated work
vectors; :func:`run` is the shared driver (true-residual check, restarts on
drift or breakdown, finite guard, history, callback).  Only
:mod:`isph.poisson.solvers` should import this module.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from numba import njit
from scipy.linalg.blas import dgemv

from ..errors import InputError
from .operator import CSROperator, Operator
from .preconditioners import Preconditioner, as_square_csr
from .symmetry import is_sign_symmetric

#: restarts from the current iterate after residual drift or a breakdown
MAX_RESTARTS = 3
#: breakdown reasons; a method returning ``info = -k`` broke down for ``BREAKDOWNS[k - 1]``
BREAKDOWNS = (
    "a recurrence scalar vanished (to round-off) or overflowed (rho, delta, epsilon, beta "
    "or <p, Ap> = 0)",
    "omega = 0 (BiCGSTAB stabilisation step failed)",
    "the iterate became non-finite; the run's finite starting iterate is returned",
    "the Hessenberg matrix is singular (GMRES)",
    "the residual stagnated: at its rate over the stagnation window the tolerance would "
    "not be reached within maxiter",
)
_CONVERGED, _MAXITER = 0, 1
#: ``info`` of a solve stopped by the stagnation test (not restarted: the same
#: iterate would stagnate again; a fallback solver is the remedy)
STAGNATED = -5


def default_maxiter(n: int) -> int:
    """Default iteration cap: ``min(max(10 n, 100), 20000)``."""
    return min(max(10 * n, 100), 20_000)


# --- kernels: one pass over memory each, no temporaries ------------------------


@njit(cache=True)
def _axpby(a, x, b, y):  # pragma: no cover - numba
    """y = a x + b y; returns y . y (fuses the residual norm into the update)."""
    ss = 0.0
    for i in range(y.size):
        v = a * x[i] + b * y[i]
        y[i] = v
        ss += v * v
    return ss


@njit(cache=True)
def _signed_dot(s, x, y):  # pragma: no cover - numba
    """sum_i s_i x_i y_i (s: int8 signs)."""
    acc = 0.0
    for i in range(x.size):
        acc += s[i] * (x[i] * y[i])
    return acc


def _dot(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.dot(x, y))


@njit(cache=True)
def _dot_norms(x, y):  # pragma: no cover - numba
    """(x . y, x . x, y . y) in one pass: a Lanczos scalar and the norms that scale it."""
    xy = xx = yy = 0.0
    for i in range(x.size):
        xy += x[i] * y[i]
        xx += x[i] * x[i]
        yy += y[i] * y[i]
    return xy, xx, yy


def _vanishing(x: np.ndarray, y: np.ndarray) -> tuple[float, bool]:
    """(x . y, breakdown?): the scalar, and whether it is zero, non-finite, or smaller
    than its own round-off, |x . y| <= 4 sqrt(n) eps ||x|| ||y||.

    A computed <x, y> below that bound cannot be told from 0 (a near breakdown):
    dividing by it gives iterates of arbitrary size (BiCG's residual reached 1e39,
    and QMR ran to maxiter at residual 1, on a system with b^T A b = 0; see
    ``docs/stress.md``).
    """
    xy, xx, yy = _dot_norms(x, y)
    tiny = 4.0 * math.sqrt(x.size) * _EPS * math.sqrt(xx) * math.sqrt(yy)
    return xy, (_bad(xy) or abs(xy) <= tiny)


_EPS = float(np.finfo(np.float64).eps)


def norm(x: np.ndarray) -> float:
    return math.sqrt(np.dot(x, x))


def _advance(mon, x, r, alpha, p, q) -> int | None:
    """x += alpha p, r -= alpha q (q = A p), record ||r||: the shared end of an iteration."""
    _axpby(alpha, p, 1.0, x)
    return mon.step(math.sqrt(_axpby(-alpha, q, 1.0, r)))


def _bad(v: float) -> bool:
    """A recurrence scalar that would break the method (zero, NaN or inf)."""
    return v == 0.0 or not math.isfinite(v)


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


def sign_symmetry(A: sp.csr_array | Operator, M: object) -> np.ndarray | None:
    """s = sign(diag A) as int8 if S A is symmetric and M^{-T} = S M^{-1} S, else None.

    Every Poisson system of isph with a symmetric Laplacian qualifies: Dirichlet
    identity rows (+1) beside negative-definite Laplacian rows make A indefinite
    but S A symmetric, and jacobi, ic and (symmetric) amg satisfy the relation.
    One pass over A (no transpose is formed).  An :class:`Operator` is not tested:
    it qualifies when it says it is symmetric and its diagonal is positive (S = I).
    """
    if M is not None and not isinstance(M, Preconditioner):
        return None  # an arbitrary operator: nothing known about its transpose
    s = A.diagonal_signs() if isinstance(A, Operator) else np.sign(A.diagonal())
    if not np.all(s != 0):
        return None
    if M is not None and not M.sign_symmetric(s):
        return None
    if isinstance(A, Operator):
        return s.astype(np.int8) if A.symmetric and np.all(s > 0) else None
    if not is_sign_symmetric(A, s):
        return None
    return s.astype(np.int8)


class StagnationTest:
    """The stagnation test of a solve, fed the residual norm of each iteration.

    With a window w it says stop when the best residual of the last w
    iterations, at the rate it fell over them, would not reach the tolerance
    within maxiter: rate = log(best_k / best_{k-w}) / w, stop if
    best_k >= best_{k-w} or k + log(tol / best_k) / rate > maxiter.  It stops
    only solves that this extrapolation says will fail anyway.  isph's methods
    (:class:`_Monitor`) and the PETSc backend's convergence test
    (:mod:`isph.poisson.petsc`) both ask it.

    Parameters
    ----------
    window : int
    tol : float
        The absolute tolerance of the solve.
    maxiter : int
        Its iteration cap.
    """

    def __init__(self, window: int, tol: float, maxiter: int) -> None:
        self.window, self.tol, self.maxiter = window, tol, maxiter
        self.best: list[float] = []  # running minimum of the absolute residual

    def __call__(self, iterations: int, rnorm: float) -> bool:
        """True when the solve, after `iterations` with residual `rnorm`, should stop."""
        best = self.best
        best.append(min(rnorm, best[-1]) if best else rnorm)
        w = self.window
        if len(best) <= w:
            return False
        now, before = best[-1], best[-1 - w]
        if now >= before:
            return True
        rate = math.log(now / before) / w
        return iterations + math.log(self.tol / now) / rate > self.maxiter


class _Monitor:
    """Counts iterations, records the residual history, calls the callback, decides stop.

    With a stagnation `window` the solve stops (``STAGNATED``) when
    :class:`StagnationTest` says so.
    """

    def __init__(self, x, scale, tol, maxiter, callback, window=None) -> None:
        self.x, self.scale, self.tol, self.maxiter = x, scale, tol, maxiter
        self.callback = callback
        self.stagnation = None if window is None else StagnationTest(window, tol, maxiter)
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
        if self.stagnation is not None and self.stagnation(self.iterations, rnorm):
            return STAGNATED
        return None


def run(
    steps, A, b, x0, rtol, atol, maxiter, M, callback, transpose=False, stagnation=None, **options
):
    """Shared driver: set-up, true-residual checks, restarts, finite-iterate guard.

    `stagnation`: the window of the stagnation test (see :class:`_Monitor`), None: off.
    """
    if not isinstance(A, Operator):
        A = as_square_csr(A)
    n = A.shape[0]
    b = np.ascontiguousarray(b, dtype=np.float64).ravel()
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=np.float64).ravel()
    if b.shape != (n,) or x.shape != (n,):
        raise InputError(f"b and x0 must have shape ({n},) to match A; got {b.shape}, {x.shape}")
    maxiter = default_maxiter(n) if maxiter is None else int(maxiter)
    fast = getattr(steps, "sign_symmetric", None)
    signs = sign_symmetry(A, M) if fast is not None else None
    if signs is not None:  # S A symmetric and M^{-T} = S M^{-1} S: no A^T, no M^{-T}
        steps, transpose, options = fast, False, {**options, "signs": signs}
    op = A if isinstance(A, Operator) else CSROperator(A)
    op_t = op.transposed() if transpose else None  # fast CSR product with A^T
    apply, apply_t = _preconditioner(M)
    bnorm = norm(b)
    tol = max(rtol * bnorm, atol)
    mon = _Monitor(x, bnorm if bnorm > 0 else 1.0, tol, maxiter, callback, stagnation)
    status, runs, best, best_rnorm = None, 0, None, math.inf
    zero_start = x0 is None  # r = b: no product for it
    while True:
        r = b.copy() if zero_start else b - A @ x
        rnorm = norm(r)
        if runs == 0 and not zero_start and rnorm >= bnorm:
            # a start no nearer than zero (a warm start whose noise the operator
            # amplifies) is dropped: r = b is then the smaller residual to start from
            x[:] = 0.0
            r, rnorm = b.copy(), bnorm
        zero_start = False
        if rnorm <= tol:
            mon.start(rnorm)
            return x, 0, np.array(mon.history)
        if rnorm < best_rnorm:
            best, best_rnorm = x.copy(), rnorm
        if status == STAGNATED or mon.iterations >= maxiter or runs > MAX_RESTARTS:
            # the best restart point, not the last iterate: a near breakdown can blow
            # the iterate up while it stays finite (a restart from it may still recover)
            x[:] = best
            mon.start(best_rnorm)
            info = status if status is not None and status < 0 else max(mon.iterations, 1)
            return x, info, np.array(mon.history)
        mon.start(rnorm)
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


def cg_steps(op, op_t, b, x, r, apply, apply_t, mon):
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


def bicg_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned BiCG, [1] Fig. 2.7, shadow residual r~ = r0."""
    rt = r.copy()
    z, zt, p, pt, q, qt = _zeros(x, 6)
    rho_prev = math.inf
    while True:
        apply_t(rt, zt)
        rho, broken = _vanishing(apply(r, z), rt)
        if broken:
            return -1
        beta = rho / rho_prev
        _axpby(1.0, z, beta, p)
        _axpby(1.0, zt, beta, pt)
        op(p, q)
        ptq, broken = _vanishing(pt, q)
        if broken:
            return -1
        alpha = rho / ptq
        _axpby(-alpha, op_t(pt, qt), 1.0, rt)
        status = _advance(mon, x, r, alpha, p, q)
        if status is not None:
            return status
        rho_prev = rho


def cgs_steps(op, op_t, b, x, r, apply, apply_t, mon):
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


def bicgstab_steps(op, op_t, b, x, r, apply, apply_t, mon):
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


class _QuasiMinimal:
    """The quasi-minimisation of both QMR forms ([1] Fig. 2.8, last block): theta,
    gamma, eta and the fused update of d, s, x and r from p and p~ = A p."""

    def __init__(self, x: np.ndarray) -> None:
        self.gamma, self.eta, self.theta = 1.0, -1.0, 0.0
        self.d, self.s = np.zeros_like(x), np.zeros_like(x)

    def step(self, rho_prev, rho, beta, p, pt, x, r, mon) -> int | None:
        gamma_prev = self.gamma
        theta_prev, theta = self.theta, rho / (gamma_prev * abs(beta))
        gamma = 1.0 / math.sqrt(1.0 + theta * theta)
        if _bad(gamma):
            return -1
        self.eta = -self.eta * rho_prev * gamma * gamma / (beta * gamma_prev * gamma_prev)
        self.gamma, self.theta = gamma, theta
        rr = _qmr_update(self.eta, (theta_prev * gamma) ** 2, p, pt, self.d, self.s, x, r)
        return mon.step(math.sqrt(rr))


def qmr_steps(op, op_t, b, x, r, apply, apply_t, mon):
    """Preconditioned QMR without look-ahead, [1] Fig. 2.8 with M1 = M, M2 = I.

    The scalings v = v~/rho, y = y/rho, w = z = w~/xi are folded into the
    coefficients of the updates that use them (no extra vector passes).  The
    residual r is updated explicitly (r -= s, s = A d), so its norm is the history.
    """
    vt, y, wt, zt, p, q, pt = _zeros(x, 7)
    np.copyto(vt, r)
    rho = norm(apply(vt, y))
    np.copyto(wt, r)
    xi = norm(wt)
    eps, qm = math.inf, _QuasiMinimal(x)
    while True:
        if _bad(rho) or _bad(xi):
            return -1
        delta = _dot(wt, y) / (rho * xi)
        if _bad(delta):
            return -1
        apply_t(wt, zt)  # z~ = M^{-T} z, unscaled by 1/xi
        _axpby(1.0 / rho, y, -xi * delta / eps, p)  # p = y~ - (xi delta / eps) p
        _axpby(1.0 / xi, zt, -rho * delta / eps, q)  # q = z~ - (rho delta / eps) q
        eps, broken = _vanishing(q, op(p, pt))
        if broken:
            return -1
        beta = eps / delta
        if _bad(beta):
            return -1
        _axpby(1.0, pt, -beta / rho, vt)  # v~ = p~ - beta v
        rho_prev, rho = rho, norm(apply(vt, y))
        op_t(q, wt, -beta / xi)  # w~ = A^T q - beta w
        xi = norm(wt)
        status = qm.step(rho_prev, rho, beta, p, pt, x, r, mon)
        if status is not None:
            return status


def qmr_sign_symmetric_steps(op, op_t, b, x, r, apply, apply_t, mon, signs):
    """QMR for a sign-symmetric system: S A symmetric and M^{-T} = S M^{-1} S.

    With the shadow start w~ = S r (Templates takes r; for S = +-I the two are the
    same up to a scale, to which QMR is blind) the left Lanczos vectors stay
    multiples of the right ones, w~_k = c_k S v~_k and q_k = c_{k+1} S p_k
    (Freund & Nachtigal's J-symmetric Lanczos, J = S; R. W. Freund, N. M.
    Nachtigal, SIAM J. Sci. Comput. 16 (1995) 58-78): since A^T S = S A and
    M^{-T} S = S M^{-1}, z~ = (c rho / xi) S y / rho and A^T q = c' S A p, so an
    iteration needs one product with A and one preconditioner solve instead of
    two of each.  The scalars are those of :func:`qmr_steps` with
    xi = |c| ||v~||, delta = c <S v~, y> / (rho xi), eps = c' <S p, A p> and
    c' = c rho / xi.
    """
    vt, y, p, pt = _zeros(x, 4)
    np.copyto(vt, r)
    rho = norm(apply(vt, y))
    c = 1.0
    xi = norm(vt)  # ||w~|| = |c| ||v~||, S preserves norms
    eps, qm = math.inf, _QuasiMinimal(x)
    while True:
        if _bad(rho) or _bad(xi):
            return -1
        delta = c * _signed_dot(signs, vt, y) / (rho * xi)
        if _bad(delta):
            return -1
        _axpby(1.0 / rho, y, -xi * delta / eps, p)  # p = y~ - (xi delta / eps) p
        c_next = c * rho / xi  # q = c_next S p
        eps = c_next * op.signed_dot(p, pt, signs)  # p~ = A p
        if _bad(eps):
            return -1
        beta = eps / delta
        if _bad(beta):
            return -1
        vnorm = math.sqrt(_axpby(1.0, pt, -beta / rho, vt))  # v~ = p~ - beta v
        rho_prev, rho = rho, norm(apply(vt, y))
        c = c_next  # w~ = A^T q - beta w = c_next S v~
        xi = abs(c) * vnorm
        status = qm.step(rho_prev, rho, beta, p, pt, x, r, mon)
        if status is not None:
            return status


#: the driver switches QMR to this variant when the system allows it
qmr_steps.sign_symmetric = qmr_sign_symmetric_steps


def gmres_steps(op, op_t, b, x, r, apply, apply_t, mon, restart=30):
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
        beta = norm(r)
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
            hn = norm(w)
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
