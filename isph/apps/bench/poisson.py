"""``isph bench poisson``: the Poisson pipeline against plain scipy references.

In one process, per problem size:

* neighbour search: :func:`isph.neighbours.find_neighbours` against
  ``scipy.spatial.cKDTree.query_pairs`` (pairs both ways, pair vectors and
  distances, the same output);
* assembly: :func:`isph.poisson.assemble_laplacian` against a plain
  numpy + ``scipy.sparse.coo_matrix(...).tocsr()`` build of the same matrix
  (checked equal);
* the solve for each method x preconditioner: every preconditioner is built
  once; a probe of ``--probe`` iterations measures the time per iteration and
  the residual reduction per iteration, from which the iterations to ``--rtol``
  are estimated; if setup + estimated solve fit in ``--max-solve-seconds`` the
  solve is run to the end, otherwise the measured time per iteration and the
  *estimated* iterations and total are reported, marked ``est.``;
* the time per Krylov iteration next to its memory-bandwidth floor: the bytes
  of the vectors, CSR arrays and preconditioner data one iteration must touch
  (counted from :mod:`isph.poisson.krylov`, see ``WORK``) over a measured copy
  bandwidth.  QMR + Jacobi is always timed over ``--floor-iterations``
  iterations, whatever its convergence;
* the default pipeline end to end (``solve_poisson`` with its defaults and the
  given preconditioner),

then the growth of neighbours + assembly with n and a summary of the targets.
Times are medians of ``--repeat`` runs, with BLAS limited to one thread.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ...config import one_blas_thread
from ...kernels import get_kernel
from ...neighbours import find_neighbours
from ...poisson import PRECONDITIONERS, SOLVERS, assemble_laplacian, solve, solve_poisson
from ...poisson.gallery import box_problem
from ...poisson.krylov import default_maxiter, sign_symmetry
from ...poisson.laplacian import ETA2

__all__ = ["WORK", "add_arguments", "iteration_bytes", "run"]

#: Per-iteration work of each Krylov method of :mod:`isph.poisson.krylov`, outside
#: the preconditioner: (vector passes, products with A or A^T, preconditioner
#: applications).  A vector pass is a read or a write of n doubles (an int8 sign
#: vector counts 1/8); a product with A reads its input and writes its output
#: (2 passes, 3 with ``beta``) besides the CSR arrays.
#:
#: * qmr (:func:`qmr_steps`): dot (2), two axpby (3 each), A p (2), dot (2), the v~
#:   axpby (3), norm (1), A^T q - beta w (3), norm (1), fused update (10): 30.
#: * qmr-S (:func:`qmr_sign_symmetric_steps`, used when S A is symmetric):
#:   signed dot (2 1/8), axpby (3), A p fused with a signed dot (2 1/8), axpby
#:   (3), norm (1), fused update (10): 21.25.
#: * cg: dot (2), axpby (3), A p (2), dot (2), x and r updates (3 each): 15.
#: * bicg: dot (2), two axpby (6), A p (2), dot (2), A^T p~ (2), axpby (3), x, r (6): 23.
#: * cgs: dot (2), copy + 3 axpby (11), A (2), dot (2), copy + axpby (5), u += q (3),
#:   A (2), x, r (6): 33.
#: * bicgstab: dot (2), two axpby (6), A (2), dot (2), axpby (3), A (2), two dots
#:   (3), three updates (9): 29.
#: * gmres (restart m = 30, CGS2): Arnoldi step j costs 4 j + 15 passes, 2 m + 13 on
#:   average, plus ~1.5 per iteration for the cycle's correction and residual.
WORK = {
    "qmr": (30.0, 2, 2),
    "qmr-S": (21.25, 1, 1),
    "cg": (15.0, 1, 1),
    "bicg": (23.0, 2, 2),
    "cgs": (33.0, 2, 2),
    "bicgstab": (29.0, 2, 2),
    "gmres": (2 * 30 + 14.5, 1, 1),
}
#: vector passes of one preconditioner application (copy; multiply by 1/diag)
_DIAGONAL_PASSES = {"none": 2.0, "jacobi": 3.0}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sizes",
        default="1e4,1e5,1e6",
        help="2D particle counts, comma separated (default 1e4,1e5,1e6)",
    )
    p.add_argument("--sizes-3d", default="1e5", help="3D particle counts (default 1e5)")
    p.add_argument("--repeat", type=int, default=3, help="repeats per timing (median)")
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument(
        "--max-solve-seconds",
        type=float,
        default=60.0,
        help="run a solve to the end only if setup + estimated solve fit in this; "
        "otherwise report the probe's time per iteration and the estimate (est.)",
    )
    p.add_argument("--probe", type=int, default=10, help="iterations of the probe solve")
    p.add_argument(
        "--floor-iterations",
        type=int,
        default=30,
        help="iterations over which QMR + Jacobi is timed against the bandwidth floor",
    )
    p.add_argument("--best", default="amg", help="preconditioner of the end-to-end pipeline")


def _median_time(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def copy_bandwidth(nbytes: int = 256 * 2**20, repeat: int = 5) -> float:
    """Bytes per second of a warm ``np.copyto`` (read + write counted)."""
    src = np.ones(nbytes // 8)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    t, _ = _median_time(lambda: np.copyto(dst, src), repeat)
    return 2 * src.nbytes / t


def reference_neighbours(x: np.ndarray, rc: float):
    """cKDTree pairs in both directions plus self pairs, with pair vectors and distances."""
    pairs = cKDTree(x).query_pairs(rc, output_type="ndarray")
    n = x.shape[0]
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    dx = x[i] - x[j]
    return i, j, dx, np.sqrt(np.einsum("pa,pa->p", dx, dx))


def reference_assembly(i, j, r, n: int, dim: int, h: float, volume: float, kernel: str):
    """The brookshaw matrix in plain numpy + COO -> CSR (duplicates summed, sorted)."""
    off = i != j
    i, j, r = i[off], j[off], r[off]
    k = get_kernel(kernel)
    F = k.dWdR(r, h, dim) / h * r / (r * r + ETA2 * h * h)
    a = -2.0 * volume * F
    diag = -np.bincount(i, weights=a, minlength=n)
    rows = np.concatenate([i, np.arange(n)])
    cols = np.concatenate([j, np.arange(n)])
    return sp.coo_matrix((np.concatenate([a, diag]), (rows, cols)), shape=(n, n)).tocsr()


def _csr_bytes(A) -> float:
    """Bytes of one pass over a CSR matrix: float64 data, int32 indices, int64 indptr."""
    return 12.0 * A.nnz + 8.0 * (A.shape[0] + 1)


def _apply_bytes(M, n: int) -> float | None:
    """Bytes one application of preconditioner M touches (None: not counted)."""
    name = getattr(M, "name", None)
    if name in _DIAGONAL_PASSES:
        return 8.0 * n * _DIAGONAL_PASSES[name]
    if name == "ic":  # forward and backward solve with L, 6 vector passes
        return 2.0 * _csr_bytes(M.L) + 48.0 * n
    if name == "amg" and hasattr(M, "coarse") and not hasattr(M, "levels_t"):
        # the numba cycle: per visit of a level two passes over A_l and P_l and ~8
        # vector passes (sweep, residual, scatter, correction), level l visited
        # gamma^l times (W: gamma = 2), each visit after a level's first preceded by a
        # residual (a pass over A_l, 3 vector passes); the sign multiply; the dense
        # coarse solve once per visit of the last smoothed level
        total, visits = 24.0 * n, 1
        for k, lvl in enumerate(M.levels):
            A, P = lvl.A, lvl.P
            total += visits * (2.0 * _csr_bytes(A) + 2.0 * _csr_bytes(P) + 64.0 * A.shape[0])
            if k > 0:
                total += (visits - visits // M.gamma) * (_csr_bytes(A) + 24.0 * A.shape[0])
            visits *= M.gamma
        return total + 8.0 * M.coarse.size * (visits // M.gamma)
    if name == "ilu":  # one pass over L and U, permutations and 6 vector passes
        lu = M.lu
        return 12.0 * (lu.L.nnz + lu.U.nnz) + 8.0 * 2 * (n + 1) + 48.0 * n + 16.0 * n
    return None


def iteration_bytes(variant: str, A, M) -> float | None:
    """Bytes one iteration of `variant` (a key of ``WORK``) touches with preconditioner M."""
    passes, products, applies = WORK[variant]
    pc = _apply_bytes(M, A.shape[0])
    if pc is None:
        return None
    return passes * 8.0 * A.shape[0] + products * _csr_bytes(A) + applies * pc


def _variant(method: str, A, M) -> str:
    """The recurrence `solve` runs: qmr switches to qmr-S on sign-symmetric systems."""
    if method == "qmr" and sign_symmetry(A, M) is not None:
        return "qmr-S"
    return method


def _problem(dim: int, n: float):
    m = max(4, round(float(n) ** (1.0 / dim)))
    return box_problem(dim, m, disorder="jittered")


def _quiet(fn: Callable[[], object]) -> object:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn()


def bench_stages(p, repeat: int) -> dict:
    """Neighbour search and assembly against cKDTree and numpy + COO (matrices compared)."""
    n, dim, kernel = p.n, p.dim, "quartic"
    rc = get_kernel(kernel).support * p.h
    t_nl, nl = _median_time(lambda: find_neighbours(p.points, p.h), repeat)
    t_as, A = _median_time(lambda: assemble_laplacian(nl, p.volume), repeat)
    t_kd, ref = _median_time(lambda: reference_neighbours(p.points, rc), repeat)
    i, j, _, r = ref
    t_coo, B = _median_time(
        lambda: reference_assembly(i, j, r, n, dim, p.h, p.volume, kernel), repeat
    )
    agree = float(abs(A - B).max() / abs(B).max())
    return dict(
        dim=dim, n=n, nnz=A.nnz, neighbours=t_nl, assembly=t_as, ckdtree=t_kd, coo=t_coo,
        agreement=agree, pairs_agree=bool(nl.nnz == r.size),
    )  # fmt: skip


def _timed_iterations(A, b, method: str, M, maxiter: int, rtol: float) -> dict:
    """Run `maxiter` iterations at most: time per iteration and residual reduction.

    The time per iteration is taken from the callback's clock, so the driver's
    set-up is not counted, except for GMRES, which forms its iterate only for a
    callback (an extra product per iteration): it is timed as a whole.
    """
    stamps: list[float] = []
    clock = None if method == "gmres" else (lambda _: stamps.append(time.perf_counter()))
    res = _quiet(
        lambda: solve(
            A, b, method=method, preconditioner=M, rtol=rtol, maxiter=maxiter, callback=clock
        )
    )
    k = len(stamps)
    per_it = (
        (stamps[-1] - stamps[0]) / (k - 1)
        if k > 1
        else res.timings["solve"] / max(res.iterations, 1)
    )
    h = res.residuals
    rate = float((h[-1] / h[0]) ** (1.0 / (len(h) - 1))) if len(h) > 1 and h[0] > 0 else 1.0
    return dict(result=res, per_iteration=per_it, rate=rate)


def bench_solve(A, b, method: str, pc: str, M, setup: float, args, bandwidth: float) -> dict:
    """One method x preconditioner: probe, estimate, full solve if it fits the budget.

    The full solve is capped by the time budget (``--max-solve-seconds`` at the
    probe's time per iteration), so a method whose convergence slows down after
    the probe (restarted GMRES, Krylov methods past their superlinear start)
    stops near the budget and is reported as not converged; an estimate from
    the probe alone is only a lower bound for those.
    """
    row = dict(method=method, preconditioner=pc, setup=setup)
    try:
        variant = _variant(method, A, M)
        probe = _timed_iterations(A, b, method, M, args.probe, args.rtol)
    except ValueError as exc:  # refused: e.g. cg on a non-symmetric matrix
        row["skipped"] = str(exc).split(";")[0]
        return row
    row["variant"] = variant
    nbytes = iteration_bytes(variant, A, M)
    if nbytes is not None:
        row["floor"] = nbytes / bandwidth
    res, per_it, rate = probe["result"], probe["per_iteration"], probe["rate"]
    if res.converged:
        row.update(iterations=res.iterations, solve=res.timings["solve"], per_iteration=per_it,
                   converged=True, estimated=False)  # fmt: skip
        return row
    estimate = (
        math.ceil(res.iterations * math.log(args.rtol) / math.log(res.residuals[-1]))
        if 0.0 < rate < 1.0
        else math.inf
    )
    row.update(per_iteration=per_it, rate=rate, probe=res.iterations)
    if setup + estimate * per_it > args.max_solve_seconds:
        row.update(iterations=estimate, solve=estimate * per_it, converged=False, estimated=True)
        return row
    budget = max(int((args.max_solve_seconds - setup) / per_it), estimate)
    cap = min(default_maxiter(A.shape[0]), budget)
    full = _quiet(lambda: solve(A, b, method=method, preconditioner=M, rtol=args.rtol, maxiter=cap))
    its = max(full.iterations, 1)
    row.update(
        iterations=full.iterations, solve=full.timings["solve"], converged=full.converged,
        per_iteration=full.timings["solve"] / its, estimated=False, capped=cap,
        budget=args.max_solve_seconds,
    )  # fmt: skip
    return row


def bench_floor(A, b, M, args) -> dict:
    """QMR + Jacobi over a fixed number of iterations against its bandwidth floor."""
    bandwidth = copy_bandwidth()  # measured next to the run it is compared with
    variant = _variant("qmr", A, M)
    timed = _timed_iterations(A, b, "qmr", M, args.floor_iterations, 1e-300)
    nbytes = iteration_bytes(variant, A, M)
    return dict(
        variant=variant, iterations=timed["result"].iterations,
        per_iteration=timed["per_iteration"], bytes=nbytes, bandwidth=bandwidth,
        floor=nbytes / bandwidth,
    )  # fmt: skip


def bench_size(dim: int, n_target: float, args: argparse.Namespace, setups: dict) -> dict:
    """Everything for one problem size; `setups` carries preconditioner set-up times
    from the smaller sizes (a set-up predicted beyond the budget is not attempted)."""
    p = _problem(dim, n_target)
    rep = args.repeat if p.n <= 2e5 else max(1, min(args.repeat, 2))
    out = bench_stages(p, rep)
    # the system of the default pipeline (brookshaw, Dirichlet; S A symmetric)
    base = _quiet(lambda: solve_poisson(**p.arguments(), maxiter=1))
    A, b = sp.csr_array(base.matrix), base.rhs
    bandwidth = copy_bandwidth()
    out.update(bandwidth=bandwidth, solves=[])
    with one_blas_thread():
        jacobi = PRECONDITIONERS.get("jacobi")(A)
        out["floor"] = bench_floor(A, b, jacobi, args)
        for pc in PRECONDITIONERS:
            M, setup, why = _build(pc, A, p.n, dim, setups, args.max_solve_seconds)
            for method in SOLVERS:
                if M is None:
                    out["solves"].append(dict(method=method, preconditioner=pc, skipped=why))
                else:
                    out["solves"].append(bench_solve(A, b, method, pc, M, setup, args, bandwidth))
            del M
    t_e2e, res = _median_time(
        lambda: _quiet(
            lambda: solve_poisson(**p.arguments(), preconditioner=args.best, rtol=args.rtol)
        ),
        1 if p.n > 2e5 else rep,
    )
    out["pipeline"] = dict(
        preconditioner=args.best, seconds=t_e2e, iterations=res.iterations,
        converged=res.converged, error=p.error(res.u), timings=res.timings,
    )  # fmt: skip
    return out


def _build(pc: str, A, n: int, dim: int, setups: dict, budget: float):
    """(M, setup seconds, reason if not built); predicts the set-up from smaller sizes."""
    known = setups.get((dim, pc))
    if known is not None:
        n0, t0 = known
        predicted = t0 * (n / n0) ** 1.2
        if predicted > budget:
            return None, 0.0, f"set-up est. {predicted:.0f} s (from n = {n0:,}) > budget"
    t = time.perf_counter()
    try:
        M = _quiet(lambda: PRECONDITIONERS.get(pc)(A))
    except ValueError as exc:
        return None, 0.0, str(exc).split(";")[0]
    setup = time.perf_counter() - t
    setups[(dim, pc)] = (n, setup)
    return M, setup, ""


def _print(out: dict) -> None:
    d, n = out["dim"], out["n"]
    print(f"\n== {d}D, n = {n:,} particles, nnz = {out['nnz']:,} ==")
    ours = out["neighbours"] + out["assembly"]
    ref = out["ckdtree"] + out["coo"]
    print(f"{'stage':28s} {'isph [s]':>10s} {'reference [s]':>14s} {'speed-up':>9s}")
    print(f"{'neighbours vs cKDTree':28s} {out['neighbours']:10.3f} {out['ckdtree']:14.3f} "
          f"{out['ckdtree'] / out['neighbours']:8.1f}x")  # fmt: skip
    print(f"{'assembly vs numpy+COO':28s} {out['assembly']:10.3f} {out['coo']:14.3f} "
          f"{out['coo'] / out['assembly']:8.1f}x")  # fmt: skip
    print(f"{'neighbours + assembly':28s} {ours:10.3f} {ref:14.3f} {ref / ours:8.1f}x"
          f"   (matrices agree to {out['agreement']:.1e})")  # fmt: skip
    fl = out["floor"]
    print(f"\nqmr + jacobi ({fl['variant']}), {fl['iterations']} iterations: "
          f"{fl['per_iteration'] * 1e3:.2f} ms/iter; bandwidth floor {fl['floor'] * 1e3:.2f} ms "
          f"({fl['bytes'] / 1e6:.0f} MB at {fl['bandwidth'] / 1e9:.1f} GB/s): "
          f"{fl['per_iteration'] / fl['floor']:.1f}x the floor")  # fmt: skip
    print(f"\n{'method':9s} {'precond':8s} {'variant':8s} {'setup [s]':>9s} {'iters':>7s} "
          f"{'solve [s]':>10s} {'ms/iter':>8s} {'floor ms':>8s} {'x floor':>7s}  note")  # fmt: skip
    for s in out["solves"]:
        if "skipped" in s:
            dash = "-"
            print(f"{s['method']:9s} {s['preconditioner']:8s} {dash:8s} {dash:>9s} {dash:>7s} "
                  f"{dash:>10s} {dash:>8s} {dash:>8s} {dash:>7s}  "
                  f"skipped: {s['skipped'][:70]}")  # fmt: skip
            continue
        its, solve_s = _iterations_and_time(s)
        floor = f"{s['floor'] * 1e3:8.2f}" if "floor" in s else f"{'-':>8s}"
        ratio = f"{s['per_iteration'] / s['floor']:7.1f}" if "floor" in s else f"{'-':>7s}"
        if s["estimated"]:
            note = (f"estimated from a {s['probe']}-iteration probe, residual x {s['rate']:.3f}"
                    " per iteration")  # fmt: skip
        else:
            note = "" if s["converged"] else "NOT converged"
            if not s["converged"] and s["iterations"] >= s.get("capped", math.inf):
                note += f" (stopped at the {s['budget']:g} s budget)"
        print(f"{s['method']:9s} {s['preconditioner']:8s} {s['variant']:8s} {s['setup']:9.3f} "
              f"{its:>7s} {solve_s:>10s} {s['per_iteration'] * 1e3:8.2f} {floor} {ratio}  "
              f"{note}")  # fmt: skip
    pl = out["pipeline"]
    t = pl["timings"]
    print(f"\ndefault pipeline (solve_poisson, qmr + {pl['preconditioner']}): "
          f"{pl['seconds']:.2f} s total, {pl['iterations']} iterations, "
          f"converged={pl['converged']}, "
          f"rel. L2 error {pl['error']:.2e}; split: neighbours {t['neighbours']:.2f}, "
          f"assembly {t['assembly']:.2f}, preconditioner {t['preconditioner']:.2f}, "
          f"solve {t['solve']:.2f} s")  # fmt: skip


def _iterations_and_time(s: dict) -> tuple[str, str]:
    """Iterations and solve time of a table row; estimates marked "est."."""
    if not s["estimated"]:
        return str(s["iterations"]), f"{s['solve']:.3f}"
    if math.isinf(s["iterations"]):
        return "est. inf", "est. inf"
    return f"est. {s['iterations']}", f"est. {s['solve']:.1f}"


def growth_exponent(results: list[dict]) -> float | None:
    """Slope of log(neighbours + assembly) against log(n) over the 2D sizes."""
    two = [r for r in results if r["dim"] == 2]
    if len(two) < 2:
        return None
    ns = np.array([r["n"] for r in two], dtype=float)
    ts = np.array([r["neighbours"] + r["assembly"] for r in two])
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def _summary(results: list[dict]) -> None:
    """The targets of the benchmark, measured."""
    print("\ntargets")
    two = [r for r in results if r["dim"] == 2]
    if two:
        big = two[-1]
        speed = (big["ckdtree"] + big["coo"]) / (big["neighbours"] + big["assembly"])
        pl = big["pipeline"]
        print(f"  neighbours + assembly vs cKDTree + COO at 2D n = {big['n']:,}: {speed:.1f}x "
              f"(target >= 3x)")  # fmt: skip
        print(f"  default pipeline (qmr + {pl['preconditioner']}) to rtol at 2D n = {big['n']:,}: "
              f"{pl['seconds']:.1f} s, converged={pl['converged']} "
              "(target < 30 s at 1e6)")  # fmt: skip
    for r in results:
        fl = r["floor"]
        print(f"  qmr + jacobi time per iteration, {r['dim']}D n = {r['n']:,}: "
              f"{fl['per_iteration'] / fl['floor']:.1f}x the bandwidth floor "
              "(target <= 3x)")  # fmt: skip
    for r in results:
        if r["dim"] == 3:
            print(f"  neighbours vs cKDTree, 3D n = {r['n']:,}: "
                  f"{r['ckdtree'] / r['neighbours']:.1f}x")  # fmt: skip
    slope = growth_exponent(results)
    if slope is not None:
        span = f"{two[0]['n']:,}..{two[-1]['n']:,}"
        print(f"  neighbours + assembly grow as n^{slope:.2f} over 2D n = {span} "
              f"(target <= n^1.15)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    sizes = [(2, float(s)) for s in args.sizes.split(",") if s]
    sizes += [(3, float(s)) for s in args.sizes_3d.split(",") if s]
    with one_blas_thread():
        # load the numba caches (or compile) before any clock starts
        _quiet(lambda: solve_poisson(**_problem(2, 100).arguments(), preconditioner=args.best))
        _quiet(lambda: solve_poisson(**_problem(3, 125).arguments(), preconditioner=args.best))
        bw = copy_bandwidth()
        print(f"copy bandwidth {bw / 1e9:.1f} GB/s (warm np.copyto, read + write)")
        results, setups = [], {}
        for dim, n in sizes:
            out = bench_size(dim, n, args, setups)
            _print(out)
            results.append(out)
    _summary(results)
    return 0
