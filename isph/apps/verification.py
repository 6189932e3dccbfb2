"""The verification suite behind ``isph verify``.

Each case solves a gallery problem with known solution and compares the
relative L2 error with a bound; convergence cases refine a problem and compare
the observed order.  Known failures (brookshaw on disordered particles, the
resolution-independent error of plain brookshaw) are run and shown with what
is expected of them, not hidden: their rows assert the failure itself.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..poisson import solve_poisson
from ..poisson.gallery import (
    PoissonProblem,
    annulus_problem,
    box_problem,
    gaussian_charge_problem,
)

__all__ = ["CASES", "ORDER_CASES", "VerificationCase", "run_verification"]


@dataclass
class VerificationCase:
    """One solve of a gallery problem with an error bound.

    ``bound`` is an upper bound on the relative L2 error; ``at_least`` a lower
    bound (a known failure that must stay visible).
    """

    name: str
    problem: Callable[[], PoissonProblem]
    laplacian: str = "consistent"
    kernel: str = "quartic"
    method: str = "qmr"
    preconditioner: str = "jacobi"
    bound: float = math.inf
    at_least: float = 0.0
    field_bound: float | None = None  # electric field error bound (electrostatics)
    note: str = ""


@dataclass
class OrderCase:
    """A refinement study: the observed order must lie in [low, high]."""

    name: str
    problem: Callable[[int], PoissonProblem]
    levels: tuple[int, ...]
    laplacian: str
    low: float = -math.inf
    high: float = math.inf
    note: str = ""


@dataclass
class Row:
    case: str
    n: int
    kernel: str
    laplacian: str
    method: str
    preconditioner: str
    iterations: int
    error: float
    seconds: float
    passed: bool
    expectation: str
    extra: dict = field(default_factory=dict)


CASES: list[VerificationCase] = [
    VerificationCase(
        "2D lattice, full support, Dirichlet",
        lambda: box_problem(2, 64, support="full"),
        laplacian="brookshaw_normalised",
        bound=1.5e-4,
    ),
    VerificationCase(
        "2D lattice, full support, Dirichlet",
        lambda: box_problem(2, 64, support="full"),
        laplacian="brookshaw",
        bound=1.5e-2,
        at_least=3e-3,
        note="plain brookshaw: resolution-independent error (lattice moment, eta)",
    ),
    VerificationCase(
        "2D jittered, Dirichlet", lambda: box_problem(2, 64, disorder="jittered"), bound=1.5e-4
    ),
    VerificationCase(
        "2D jittered, Dirichlet",
        lambda: box_problem(2, 64, disorder="jittered"),
        laplacian="brookshaw",
        at_least=5e-3,
        note="known failure: brookshaw is inconsistent on disordered particles",
    ),
    VerificationCase(
        "2D random cloud (h = 2 dx), Dirichlet",
        lambda: box_problem(2, 64, disorder="random", h_factor=2.0),
        bound=4e-4,
    ),
    VerificationCase(
        "2D jittered, mixed",
        lambda: box_problem(2, 64, disorder="jittered", boundary="mixed"),
        bound=3e-4,
    ),
    VerificationCase(
        "2D jittered, all Neumann (gauged)",
        lambda: box_problem(2, 64, disorder="jittered", boundary="neumann"),
        bound=7e-4,
    ),
    VerificationCase(
        "2D annulus, Neumann in / Dirichlet out", lambda: annulus_problem(64), bound=6e-4
    ),
    VerificationCase(
        "2D Gaussian charge in a grounded disk",
        lambda: gaussian_charge_problem(64),
        bound=7e-4,
        field_bound=1.2e-3,
        note="electrostatics: potential and E = -grad phi",
    ),
    VerificationCase(
        "3D lattice, full support, Dirichlet",
        lambda: box_problem(3, 16, support="full"),
        laplacian="brookshaw_normalised",
        bound=1.5e-3,
    ),
    VerificationCase(
        "3D jittered, mixed",
        lambda: box_problem(3, 16, disorder="jittered", boundary="mixed"),
        bound=6e-3,
    ),
    VerificationCase(
        "3D jittered, mixed (bicgstab + amg)",
        lambda: box_problem(3, 16, disorder="jittered", boundary="mixed"),
        method="bicgstab",
        preconditioner="amg",
        bound=6e-3,
    ),
]

ORDER_CASES: list[OrderCase] = [
    OrderCase(
        "order: 2D lattice, full support",
        lambda m: box_problem(2, m, support="full"),
        (16, 32, 64),
        "brookshaw_normalised",
        low=1.7,
    ),
    OrderCase(
        "order: 2D lattice, full support",
        lambda m: box_problem(2, m, support="full"),
        (16, 32, 64),
        "brookshaw",
        high=0.5,
        note="plain brookshaw does not converge at fixed h/dx",
    ),
    OrderCase(
        "order: 2D jittered, mixed",
        lambda m: box_problem(2, m, disorder="jittered", boundary="mixed"),
        (16, 32, 64),
        "consistent",
        low=1.7,
    ),
    OrderCase(
        "order: 2D jittered, mixed",
        lambda m: box_problem(2, m, disorder="jittered", boundary="mixed"),
        (16, 32, 64),
        "brookshaw",
        high=1.0,
        note="known failure on disordered particles",
    ),
    OrderCase("order: 2D annulus", annulus_problem, (16, 32, 64), "consistent", low=1.7),
    OrderCase(
        "order: 3D jittered, mixed",
        lambda m: box_problem(3, m, disorder="jittered", boundary="mixed"),
        (8, 12, 16),
        "consistent",
        low=1.7,
    ),
]


def _solve(problem: PoissonProblem, laplacian: str, kernel: str, method: str, pc: str):
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_poisson(
            **problem.arguments(),
            laplacian=laplacian,
            kernel=kernel,
            method=method,
            preconditioner=pc,
        )
    return res, time.perf_counter() - t


def _field_error(problem: PoissonProblem, res) -> float:
    """Relative L2 error of E = -grad phi inside 0.9 R (the rim row is one-sided)."""
    exact = problem.info["electric_field"]
    r = np.linalg.norm(problem.points, axis=1)
    sel = r < 0.9 * r.max()
    e = -res.gradient()
    return float(np.linalg.norm(e[sel] - exact[sel]) / np.linalg.norm(exact[sel]))


def run_case(case: VerificationCase) -> Row:
    """Solve one case and judge it."""
    p = case.problem()
    res, seconds = _solve(p, case.laplacian, case.kernel, case.method, case.preconditioner)
    err = p.error(res.u)
    passed = res.converged and case.at_least <= err <= case.bound
    extra = {}
    expectation = _expectation(case.at_least, case.bound, "error")
    if case.field_bound is not None:
        ferr = _field_error(p, res)
        extra["field_error"] = ferr
        passed = passed and ferr <= case.field_bound
        expectation += f"; E error {ferr:.2e} <= {case.field_bound:.0e}"
    return Row(
        case.name, p.n, case.kernel, case.laplacian, case.method, case.preconditioner,
        res.iterations, err, seconds, passed, expectation, extra,
    )  # fmt: skip


def run_order(case: OrderCase) -> Row:
    """Refine one problem; the order is the least-squares slope of log error vs log dx."""
    errs, dxs, seconds, n, its = [], [], 0.0, 0, 0
    for m in case.levels:
        p = case.problem(m)
        res, s = _solve(p, case.laplacian, "quartic", "qmr", "jacobi")
        errs.append(p.error(res.u))
        dxs.append(p.dx)
        seconds += s
        n, its = p.n, res.iterations
    order = float(np.polyfit(np.log(dxs), np.log(errs), 1)[0])
    passed = case.low <= order <= case.high
    return Row(
        case.name, n, "quartic", case.laplacian, "qmr", "jacobi", its, errs[-1], seconds,
        passed, _expectation(case.low, case.high, "order") + f" (observed {order:.2f})",
        {"order": order, "errors": errs},
    )  # fmt: skip


def _expectation(low: float, high: float, what: str) -> str:
    """'what >= low and what <= high', leaving out the unbounded sides."""
    parts = [f"{what} >= {low:.3g}"] if low > 0 or (what == "order" and low > -math.inf) else []
    if math.isfinite(high):
        parts.append(f"{what} <= {high:.3g}")
    return " and ".join(parts)


def run_verification(echo: Callable[[str], None] = print) -> list[Row]:
    """Run every case, print the table row by row, return the rows."""
    header = (
        f"{'case':40s} {'n':>7s} {'kernel':8s} {'laplacian':21s} {'method':8s} "
        f"{'precond':7s} {'iters':>5s} {'rel L2 err':>10s} {'seconds':>7s}  result"
    )
    echo(header)
    echo("-" * len(header))
    rows = []
    for case in [*CASES, *ORDER_CASES]:
        row = run_case(case) if isinstance(case, VerificationCase) else run_order(case)
        rows.append(row)
        status = "pass" if row.passed else "FAIL"
        echo(
            f"{row.case:40s} {row.n:7d} {row.kernel:8s} {row.laplacian:21s} {row.method:8s} "
            f"{row.preconditioner:7s} {row.iterations:5d} {row.error:10.2e} {row.seconds:7.2f}  "
            f"{status}: {row.expectation}"
        )
    failed = sum(not r.passed for r in rows)
    echo(f"\n{len(rows) - failed} of {len(rows)} verification cases passed")
    return rows
