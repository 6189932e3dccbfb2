"""``isph study poisson``: error against time of the SPH Poisson solver.

The full cartesian product of resolution x kernel x Laplacian x disorder x
method x preconditioner x tolerance is too slow and mostly redundant, so the
study runs sub-sweeps, each varying what it is about and keeping the rest at
the defaults (quartic kernel, QMR + Jacobi, rtol 1e-8, Dirichlet unit box):

``resolution``
    dim x particles (lattice with full support, lattice, jittered, random) x
    Laplacian (brookshaw, brookshaw_normalised, consistent) x >= 4 levels, each
    at rtol 1e-8 and "auto": error against time, convergence orders, auto.
``problems``
    mixed and all-Neumann boxes, an annulus, a Gaussian charge: auto against
    1e-8 where the boundary rows change the error-residual relation.
``solvers``
    every method x preconditioner at several n (a non-symmetric matrix:
    consistent; a symmetric one: brookshaw), checked against a direct solve.
``tolerance``
    rtol 1e-2 .. 1e-10 and auto at fixed discretisations.
``kernels``
    every kernel x Laplacian x 3 levels on jittered particles.

Each run records n, its settings, the relative L2 error, iterations and the
time split (neighbours, assembly, preconditioner, solve, tolerance estimate,
total).  Combinations a solver refuses (cg or ic on a non-symmetric matrix)
are recorded as "refused".
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, replace

import numpy as np
import scipy.sparse.linalg as spla

from ...errors import InputError
from ...kernels import KERNELS
from ...poisson import PRECONDITIONERS, SOLVERS, ConvergenceWarning, solve_poisson
from ...poisson.gallery import PoissonProblem, annulus_problem, box_problem, gaussian_charge_problem
from ...poisson.tolerance import auto_rtol
from .records import RunTable, add_orders

__all__ = ["LEVELS", "PoissonRun", "run_poisson_study", "solve_run", "sweeps"]

LAPLACIANS_STUDIED = ("brookshaw", "brookshaw_normalised", "consistent")
#: particle sets: label -> (disorder, support, h / dx).  Random clouds need
#: h >= ~1.6 dx for the consistent fit; 2 dx is used for every Laplacian.
PARTICLES = {
    "lattice-full": ("lattice", "full", 1.3),
    "lattice": ("lattice", "surface", 1.3),
    "jittered": ("jittered", "surface", 1.3),
    "random": ("random", "surface", 2.0),
}
#: resolution levels (particles per unit length) by (mode, dim)
LEVELS = {
    ("full", 2): (16, 32, 64, 128, 256),
    ("full", 3): (8, 12, 16, 24, 32),
    ("quick", 2): (8, 12, 16, 24),
    ("quick", 3): (6, 8, 10),
}
#: (3D stops at m = 28: the direct reference solve of m = 32 takes minutes)
SOLVER_LEVELS = {
    ("full", 2): (32, 64, 128, 256),
    ("full", 3): (8, 12, 16, 24, 28),
    ("quick", 2): (12, 24),
    ("quick", 3): (6, 8),
}
TOLERANCES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, "auto")
MAX_ITERATIONS = 5000  # unpreconditioned runs at the largest n stop here
STAGES = ("neighbours", "assembly", "preconditioner", "solve")  # solve_poisson's timings


@dataclass(frozen=True)
class PoissonRun:
    """The settings of one solve."""

    sweep: str
    dim: int = 2
    m: int = 32
    problem: str = "box-dirichlet"
    particles: str = "jittered"
    kernel: str = "quartic"
    laplacian: str = "consistent"
    method: str = "qmr"
    preconditioner: str = "jacobi"
    rtol: float | str = 1e-8
    reference: bool = False  # also solve the same system directly (spsolve)

    def make_problem(self) -> PoissonProblem:
        disorder, support, h_factor = PARTICLES[self.particles]
        kind, _, boundary = self.problem.partition("-")
        if kind == "box":
            return box_problem(
                self.dim,
                self.m,
                disorder=disorder,
                boundary=boundary,
                support=support,
                h_factor=h_factor,
                kernel=self.kernel,
            )
        if kind == "annulus":
            return annulus_problem(self.m, disorder=disorder, h_factor=h_factor)
        if kind == "gaussian":
            return gaussian_charge_problem(self.m, disorder=disorder, h_factor=h_factor)
        raise InputError(
            f"problem must be box-<boundary>, annulus or gaussian; got {self.problem!r}"
        )


def _status(message: str) -> str:
    return "refused" if "symmetric" in message else "failed"


_direct_cache: dict[tuple, tuple[np.ndarray, float]] = {}


def _direct(key: tuple, res, problem: PoissonProblem) -> tuple[np.ndarray, float]:
    """The direct solution of the system `res` solved (cached per problem and scheme)."""
    if key not in _direct_cache:
        _direct_cache.clear()  # one problem at a time: the sweep is ordered by problem
        u = spla.spsolve(res.matrix.tocsc(), res.rhs)
        if problem.floating:  # the pinned system's solution, moved to zero mean like u
            u = u - np.average(u, weights=np.broadcast_to(problem.volume, u.shape))
        _direct_cache[key] = (u, problem.error(u))
    return _direct_cache[key]


def _timed_solve(run: PoissonRun, args: dict, rtol: float, repeat: int):
    """The solve with the smallest total time of `repeat` identical solves."""
    best = None
    for _ in range(max(repeat, 1)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            res = solve_poisson(
                **args,
                kernel=run.kernel,
                laplacian=run.laplacian,
                method=run.method,
                preconditioner=run.preconditioner,
                rtol=rtol,
                maxiter=MAX_ITERATIONS,
            )
        if best is None or res.timings["total"] < best.timings["total"]:
            best = res
    return best


def solve_run(run: PoissonRun, problem: PoissonProblem | None = None, repeat: int = 1) -> dict:
    """Solve one run; return its row (settings, error, iterations, time split).

    Times are those of the fastest of `repeat` identical solves (the solves
    are deterministic; the minimum is the least disturbed by other load).
    """
    p = problem if problem is not None else run.make_problem()
    args = p.arguments()
    row = {**asdict(run), "n": p.n, "dx": p.dx, "h_factor": p.h / p.dx}
    row.pop("reference")
    tol_s, estimate = 0.0, None
    rtol = run.rtol
    if rtol == "auto":
        autos = [
            auto_rtol(**args, kernel=run.kernel, laplacian=run.laplacian)
            for _ in range(max(repeat, 1))
        ]
        rtol, estimate = autos[0].rtol, autos[0].estimated_error
        tol_s = min(a.seconds for a in autos)
    row.update(
        rtol=str(run.rtol) if run.rtol == "auto" else f"{run.rtol:.0e}",
        rtol_value=rtol,
        estimated_error=estimate,
    )
    try:
        res = _timed_solve(run, args, rtol, repeat)
    except InputError as e:
        return {**row, "status": _status(str(e)), "message": str(e)}
    t = res.timings
    finite = bool(np.all(np.isfinite(res.u)))
    row.update(
        status="ok" if res.converged else "not converged",
        converged=int(res.converged),
        iterations=res.iterations,
        residual=res.residual_norm,
        error=p.error(res.u) if finite else math.nan,
        neighbours_s=t["neighbours"],
        assembly_s=t["assembly"],
        preconditioner_s=t["preconditioner"],
        solve_s=t["solve"],
        tolerance_s=tol_s,
        total_s=t["total"] + tol_s,
        # what no stage accounts for: validation, the residual check, the result
        other_s=t["total"] - sum(t[k] for k in STAGES),
        message=res.message if not res.converged else "",
    )
    if run.reference:
        key = (run.dim, run.m, run.problem, run.particles, run.kernel, run.laplacian)
        u_direct, e_direct = _direct(key, res, p)
        row["error_direct"] = e_direct
        row["solution_diff"] = float(np.linalg.norm(res.u - u_direct) / np.linalg.norm(u_direct))
    return row


def sweeps(mode: str = "full") -> dict[str, list[PoissonRun]]:
    """The runs of every sub-sweep (mode "full" or "quick")."""
    quick = mode == "quick"
    dims = (2, 3)
    out: dict[str, list[PoissonRun]] = {}
    out["resolution"] = [
        PoissonRun("resolution", dim=d, m=m, particles=parts, laplacian=lap, rtol=rtol)
        for d in dims
        for parts in (("lattice", "jittered") if quick and d == 3 else PARTICLES)
        for lap in LAPLACIANS_STUDIED
        for m in LEVELS[mode, d]
        for rtol in (1e-8, "auto")
    ]
    levels = (16, 24) if quick else (16, 32, 64, 128)
    out["problems"] = [
        PoissonRun("problems", m=m, problem=prob, laplacian=lap, rtol=rtol, reference=True)
        for prob in ("box-mixed", "box-neumann", "annulus", "gaussian")
        for lap in ("brookshaw", "consistent")
        for m in levels
        for rtol in (1e-8, "auto")
    ]
    out["solvers"] = [
        PoissonRun(
            "solvers", dim=d, m=m, laplacian=lap, method=meth, preconditioner=pc, reference=True
        )
        for d in dims
        for m in SOLVER_LEVELS[mode, d]
        for lap in ("consistent", "brookshaw")
        for meth in SOLVERS
        for pc in PRECONDITIONERS
    ]
    fixed = (
        [PoissonRun("tolerance", m=96, laplacian=lap) for lap in ("consistent", "brookshaw")]
        if quick
        else [
            PoissonRun("tolerance", m=64, laplacian="consistent"),
            PoissonRun("tolerance", m=128, laplacian="consistent"),
            PoissonRun("tolerance", m=128, laplacian="brookshaw"),
            PoissonRun("tolerance", m=128, particles="random", laplacian="consistent"),
            PoissonRun("tolerance", m=64, problem="box-mixed", laplacian="consistent"),
            PoissonRun("tolerance", m=64, problem="annulus", laplacian="consistent"),
            PoissonRun("tolerance", dim=3, m=24, laplacian="consistent"),
            PoissonRun("tolerance", dim=3, m=24, laplacian="brookshaw"),
        ]
    )
    out["tolerance"] = [replace(f, rtol=rt, reference=True) for f in fixed for rt in TOLERANCES]
    out["kernels"] = [
        PoissonRun("kernels", m=m, kernel=k, laplacian=lap)
        for k in KERNELS
        for lap in LAPLACIANS_STUDIED
        for m in ((12, 24) if quick else (32, 64, 128))
    ]
    return out


SERIES = (
    "sweep",
    "dim",
    "problem",
    "particles",
    "kernel",
    "laplacian",
    "method",
    "preconditioner",
    "rtol",
)


def warm_up() -> None:
    """Compile (numba) and cache everything once, so no run times a compilation."""
    for lap in LAPLACIANS_STUDIED:
        for k in KERNELS:
            p = box_problem(2, 8, disorder="jittered", kernel=k)
            solve_poisson(**p.arguments(), kernel=k, laplacian=lap)
    p = box_problem(3, 6, disorder="jittered")
    for pc in PRECONDITIONERS:
        for meth in SOLVERS:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    solve_poisson(
                        **p.arguments(), laplacian="brookshaw", method=meth, preconditioner=pc
                    )
            except InputError:
                pass


def iterate(mode: str, only: tuple[str, ...] | None = None) -> Iterator[PoissonRun]:
    for name, runs in sweeps(mode).items():
        if only is None or name in only:
            yield from runs


def run_poisson_study(
    out_dir,
    mode: str = "full",
    only: tuple[str, ...] | None = None,
    echo=print,
    repeat: int = 1,
) -> RunTable:
    """Run the sub-sweeps (all, or those in `only`), writing ``runs.csv`` as it goes."""
    table = RunTable(out_dir / "runs.csv")
    warm_up()
    runs = list(iterate(mode, only))
    t0 = time.perf_counter()
    problem, key = None, None
    for k, run in enumerate(runs, 1):
        this = (run.dim, run.m, run.problem, run.particles, run.kernel)
        if this != key:  # runs are ordered so that consecutive ones share a problem
            problem, key = run.make_problem(), this
        row = table.add(solve_run(run, problem, repeat))
        echo(
            f"[{k}/{len(runs)} {time.perf_counter() - t0:6.0f} s] {run.sweep:10s} {run.dim}D "
            f"m={run.m:<4d} {run.problem:13s} {run.particles:12s} {run.kernel:14s} "
            f"{run.laplacian:20s} {run.method:8s} {run.preconditioner:6s} rtol={row['rtol']:5s} "
            f"{row['status']:8s} err={row.get('error', math.nan):.2e} "
            f"it={row.get('iterations', 0)} t={row.get('total_s', math.nan):.3f}s"
        )
    add_orders(table.rows, SERIES)
    table.write()
    return table
