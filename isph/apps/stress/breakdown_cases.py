"""Hard cases of the Krylov solvers: breakdowns, stagnation, maxiter, and the
fallback chain with each link forced to fail in turn.

References are a direct solve (SuperLU) of the same system; the breakdown
systems are built so that the failure is exact: with A = diag(C, -C) (C a
non-symmetric convection-diffusion matrix) and b = (v, v), b^T A b = 0, so
the first Lanczos scalar <r, A r> of QMR and BiCG (shadow residual r0) vanishes.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...errors import SingularSystemError
from ...poisson import solve, solve_poisson
from ...poisson.fallback import DEFAULT_CHAIN, DirectLink, FallbackChain, KrylovLink
from .base import Measurement, hard_case
from .checks import relative
from .problems import disordered_box

RTOL = 1e-8


def convection_diffusion(k: int, c: float = 0.8) -> sp.csr_array:
    """5-point diffusion plus central convection c (u_x + u_y) on a k x k grid."""
    d1 = sp.diags_array([-np.ones(k - 1), np.ones(k - 1)], offsets=[-1, 1])
    main = sp.diags_array([-np.ones(k - 1), 4 * np.ones(k), -np.ones(k - 1)], offsets=[-1, 0, 1])
    eye = sp.eye_array(k)
    lap = sp.kron(eye, main) - sp.kron(sp.diags_array([np.ones(k - 1), np.ones(k - 1)],
                                                      offsets=[-1, 1]), eye)  # fmt: skip
    return sp.csr_array(lap + 0.5 * c * (sp.kron(eye, d1) + sp.kron(d1, eye)))


def lanczos_breakdown_system(k: int = 16, seed: int = 0) -> tuple[sp.csr_array, np.ndarray]:
    """(A, b) with b^T A b = 0 to round-off: A = diag(C, -C), b = (v, v)."""
    C = convection_diffusion(k)
    v = np.random.default_rng(seed).standard_normal(k * k)
    return sp.csr_array(sp.block_diag([C, -C], format="csr")), np.concatenate([v, v])


def _recovered(chained, x: np.ndarray, exact: np.ndarray) -> tuple[bool, str]:
    """Did the default chain fall back to gmres+ilu and match the direct solve?"""
    dev = relative(x, exact)
    ok = chained.converged and chained.fallbacks == ["gmres+ilu"] and dev <= 1e-6
    its = chained.iterations
    return ok, f"chain: fell back to {chained.fallbacks}, {its} its, LU dev {dev:.1e}"


def _breakdown_case(method: str) -> Measurement:
    A, b = lanczos_breakdown_system()
    exact = spla.spsolve(A.tocsc(), b)
    plain = solve(A, b, method=method, preconditioner="none", rtol=RTOL)
    chained = DEFAULT_CHAIN.solve(A, b, method=method, preconditioner="none", rtol=RTOL)
    recovered, text = _recovered(chained, chained.x, exact)
    ok = (
        not plain.converged and "breakdown" in plain.message and plain.iterations == 0
        and np.isfinite(plain.x).all() and plain.residual_norm <= 1.0 and recovered
    )  # fmt: skip
    return Measurement(f"{method} alone: {plain.message[:60]}...; {text}", bool(ok))


@hard_case(
    "QMR breakdown",
    "breakdown",
    "b^T A b = 0, A non-symmetric: QMR reports a breakdown at once (finite x, residual "
    "<= that of x0), the chain falls back to gmres+ilu and matches LU to 1e-6",
)
def qmr_breakdown(quick: bool) -> Measurement:
    return _breakdown_case("qmr")


@hard_case(
    "BiCG breakdown",
    "breakdown",
    "as for QMR, with BiCG (it had returned an iterate of residual 5e39)",
)
def bicg_breakdown(quick: bool) -> Measurement:
    return _breakdown_case("bicg")


def cyclic_shift(n: int) -> sp.csr_array:
    """The cyclic shift e_i -> e_{i-1}: GMRES(m < n) makes no progress on b = e_1."""
    return sp.csr_array((np.ones(n), (np.arange(n), (np.arange(n) + 1) % n)), shape=(n, n))


@hard_case(
    "stagnation",
    "breakdown",
    "GMRES(30) on a cyclic shift (no progress until n iterations): the stagnation test "
    "stops it within 2 windows instead of maxiter, the chain solves it; the consistent "
    "Laplacian on a random cloud (indefinite): qmr + amg stagnates, the chain converges",
)
def stagnation(quick: bool) -> Measurement:
    n = 400
    S, e = cyclic_shift(n), np.eye(n)[0]
    t0 = time.perf_counter()
    full = solve(S, e, method="gmres", preconditioner="none")
    t_full = time.perf_counter() - t0
    window = 200
    cut = solve(S, e, method="gmres", preconditioner="none", stagnation=window)
    chained = DEFAULT_CHAIN.solve(S, e, method="gmres", preconditioner="none")
    ok = (
        not full.converged and full.iterations == 10 * n
        and not cut.converged and "stagnated" in cut.message and cut.iterations <= 2 * window
        and chained.converged and relative(chained.x, np.roll(e, 1)) <= 1e-12
    )  # fmt: skip
    cloud = disordered_box(40 if quick else 64, "random", pairs=0.0, outliers=0, seed=1)
    t0 = time.perf_counter()
    res = solve_poisson(**cloud.arguments(), laplacian="consistent", preconditioner="amg",
                        rtol=RTOL, fallback=DEFAULT_CHAIN)  # fmt: skip
    t_sph = time.perf_counter() - t0
    ok &= res.converged and (res.fallbacks == [] or "stagnated" in res.message)
    return Measurement(
        f"shift: {full.iterations} its to maxiter ({t_full:.2f} s) vs stopped at "
        f"{cut.iterations}; random cloud (n = {cloud.points.shape[0]:,}) qmr+amg: "
        f"fallbacks {res.fallbacks}, {res.iterations} its, {t_sph:.2f} s",
        bool(ok),
    )


@hard_case(
    "maxiter reached",
    "breakdown",
    "maxiter = 5: converged=False, 'not converged after 5 iterations', finite u with the "
    "true residual reported; with the chain: converged, = LU to 1e-6",
)
def maxiter(quick: bool) -> Measurement:
    cloud = disordered_box(24, 0.5, pairs=0.0, outliers=0)
    plain = solve_poisson(**cloud.arguments(), maxiter=5, rtol=RTOL)
    chained = solve_poisson(**cloud.arguments(), maxiter=5, rtol=RTOL, fallback=DEFAULT_CHAIN)
    exact = spla.spsolve(chained.matrix.tocsc(), chained.rhs)
    truth = np.linalg.norm(plain.rhs - plain.matrix @ plain.u)
    truth /= np.linalg.norm(plain.rhs[~plain.dirichlet])
    recovered, text = _recovered(chained, chained.u, exact)
    ok = (
        not plain.converged and plain.iterations == 5 and "after 5 iterations" in plain.message
        and abs(plain.residual_norm - truth) <= 1e-12 * truth and recovered
    )  # fmt: skip
    return Measurement(f"alone: {plain.message}; {text}", bool(ok))


def _forced(links: tuple, A, b, method="qmr"):
    return FallbackChain(links).solve(A, b, method=method, preconditioner="none", rtol=RTOL)


@hard_case(
    "fallback chain, links forced to fail",
    "breakdown",
    "requested qmr breaks down -> gmres+ilu; gmres+ilu forced to fail (maxiter 1) -> "
    "direct; direct skipped (n > max_n) -> not converged, best iterate, every attempt in "
    "the message; nothing can factorise A -> SingularSystemError naming every link",
)
def fallback_links(quick: bool) -> Measurement:
    A, b = lanczos_breakdown_system()
    exact = spla.spsolve(A.tocsc(), b)
    notes, ok = [], True
    first = _forced((KrylovLink("gmres", "ilu"), DirectLink()), A, b)
    ok &= first.converged and first.fallbacks == ["gmres+ilu"] and first.method == "gmres"
    notes.append(f"1: {first.fallbacks}")
    second = _forced((KrylovLink("gmres", "ilu", maxiter=1), DirectLink()), A, b)
    ok &= second.converged and second.fallbacks == ["gmres+ilu", "direct"]
    ok &= second.method == "direct" and relative(second.x, exact) <= 1e-12
    notes.append(f"2: {second.fallbacks}")
    third = _forced((KrylovLink("gmres", "ilu", maxiter=1), DirectLink(max_n=10)), A, b)
    ok &= not third.converged and third.fallbacks == ["gmres+ilu", "direct"]
    ok &= "direct skipped" in third.message and third.residual_norm < 1.0
    notes.append(f"3: not converged, residual {third.residual_norm:.1e}")
    singular = sp.csr_array(sp.diags_array(np.r_[1.0, np.zeros(9)]))
    try:
        FallbackChain().solve(singular, np.ones(10), preconditioner="jacobi")
        ok = False
        notes.append("4: no error")
    except SingularSystemError as exc:
        text = str(exc)
        ok &= all(k in text for k in ("qmr+jacobi failed", "gmres+ilu failed", "direct failed"))
        notes.append("4: SingularSystemError naming the three links")
    return Measurement("; ".join(notes), bool(ok))
