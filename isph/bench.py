"""``isph bench poisson``: the Poisson pipeline against plain scipy references.

In one process, per problem size:

* neighbour search: :func:`isph.neighbours.find_neighbours` against
  ``scipy.spatial.cKDTree.query_pairs`` (pairs both ways, pair vectors and
  distances, the same output);
* assembly: :func:`isph.poisson.assemble_laplacian` against a plain
  numpy + ``scipy.sparse.coo_matrix(...).tocsr()`` build of the same matrix
  (checked equal);
* the solve for each method x preconditioner (time to rtol, iterations, time
  per iteration) and, for QMR + Jacobi, the memory-bandwidth floor of one
  iteration: the bytes of the CSR arrays and vectors it touches over a
  measured copy bandwidth;
* the default pipeline end to end (``solve_poisson`` with its defaults and the
  given preconditioner).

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
from threadpoolctl import threadpool_limits

from .kernels import get_kernel
from .neighbours import find_neighbours
from .poisson import PRECONDITIONERS, SOLVERS, assemble_laplacian, solve, solve_poisson
from .poisson.gallery import box_problem
from .poisson.laplacian import ETA2

__all__ = ["add_arguments", "run"]

#: vector passes (reads + writes of n doubles) in one QMR + Jacobi iteration of
#: isph.poisson.krylov.qmr_steps: 2 Jacobi applies (3 each) and their norms (1),
#: the transpose apply (3), two axpby (3 each), two dots (2 each), the v~ axpby
#: (3), the two matvec outputs (2 + 3 with beta), the norm of w~ (1) and the fused
#: final update (10).
QMR_VECTOR_PASSES = 40


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=["poisson"], help="what to benchmark")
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
        help="skip a method x preconditioner whose estimated solve time exceeds this",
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


def _problem(dim: int, n: float):
    m = max(4, round(float(n) ** (1.0 / dim)))
    return box_problem(dim, m, disorder="jittered")


def bench_size(dim: int, n_target: float, args: argparse.Namespace, bandwidth: float) -> dict:
    p = _problem(dim, n_target)
    n, kernel = p.n, "quartic"
    rc = get_kernel(kernel).support * p.h
    rep = args.repeat if n <= 2e5 else max(1, min(args.repeat, 2))
    t_nl, nl = _median_time(lambda: find_neighbours(p.points, p.h), rep)
    t_as, A = _median_time(lambda: assemble_laplacian(nl, p.volume), rep)
    t_kd, ref = _median_time(lambda: reference_neighbours(p.points, rc), rep)
    i, j, _, r = ref
    t_coo, B = _median_time(lambda: reference_assembly(i, j, r, n, dim, p.h, p.volume, kernel), rep)
    agree = float(abs(A - B).max() / abs(B).max())
    out = dict(
        dim=dim, n=n, nnz=A.nnz, neighbours=t_nl, assembly=t_as, ckdtree=t_kd, coo=t_coo,
        agreement=agree, solves=[],
    )  # fmt: skip
    # the system of the default pipeline (brookshaw, Dirichlet, symmetric: cg/ic allowed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        base = solve_poisson(**p.arguments(), maxiter=1)
    M, b = base.matrix, base.rhs
    for method in SOLVERS:
        for pc in PRECONDITIONERS:
            out["solves"].append(_bench_solve(M, b, method, pc, args, bandwidth))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_e2e, res = _median_time(
            lambda: solve_poisson(**p.arguments(), preconditioner=args.best, rtol=args.rtol),
            1 if n > 2e5 else rep,
        )
    out["pipeline"] = dict(
        seconds=t_e2e, iterations=res.iterations, converged=res.converged,
        error=p.error(res.u), timings=res.timings,
    )  # fmt: skip
    return out


def _bench_solve(M, b, method: str, pc: str, args, bandwidth: float) -> dict:
    row = dict(method=method, preconditioner=pc)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            probe = solve(M, b, method=method, preconditioner=pc, rtol=args.rtol, maxiter=5)
            per_it = probe.timings["solve"] / max(probe.iterations, 1)
            # a rough iteration estimate keeps hopeless combinations out of a long run
            guess = 3.0 * math.sqrt(M.shape[0]) if pc in ("none", "jacobi") else 200.0
            if per_it * guess + probe.timings["preconditioner"] > args.max_solve_seconds:
                row["skipped"] = f"estimated {per_it * guess:.0f} s > --max-solve-seconds"
                return row
            res = solve(M, b, method=method, preconditioner=pc, rtol=args.rtol)
    except ValueError as exc:  # refused: e.g. ic/cg on a non-symmetric matrix
        row["skipped"] = str(exc).split(";")[0]
        return row
    its = max(res.iterations, 1)
    row.update(
        setup=res.timings["preconditioner"], solve=res.timings["solve"], iterations=res.iterations,
        per_iteration=res.timings["solve"] / its, converged=res.converged,
    )  # fmt: skip
    if method == "qmr" and pc == "jacobi":
        n, nnz = M.shape[0], M.nnz
        nbytes = QMR_VECTOR_PASSES * 8 * n + 2 * (12 * nnz + 8 * (n + 1))
        row["floor"] = nbytes / bandwidth
    return row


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
    print(f"\n{'method':9s} {'precond':8s} {'setup [s]':>9s} {'iters':>6s} {'solve [s]':>9s} "
          f"{'ms/iter':>8s} {'floor ms':>8s}  note")  # fmt: skip
    for s in out["solves"]:
        if "skipped" in s:
            print(f"{s['method']:9s} {s['preconditioner']:8s} {'-':>9s} {'-':>6s} {'-':>9s} "
                  f"{'-':>8s} {'-':>8s}  skipped: {s['skipped'][:70]}")  # fmt: skip
            continue
        floor = f"{s['floor'] * 1e3:8.2f}" if "floor" in s else f"{'':8s}"
        note = "" if s["converged"] else "NOT converged"
        if "floor" in s:
            note += f" {s['per_iteration'] / s['floor']:.1f}x the bandwidth floor"
        print(f"{s['method']:9s} {s['preconditioner']:8s} {s['setup']:9.3f} {s['iterations']:6d} "
              f"{s['solve']:9.3f} {s['per_iteration'] * 1e3:8.2f} {floor}  {note}")  # fmt: skip
    pl = out["pipeline"]
    t = pl["timings"]
    print(f"\ndefault pipeline (solve_poisson, qmr + {pl.get('preconditioner', '')}): "
          f"{pl['seconds']:.2f} s total, {pl['iterations']} iterations, "
          f"converged={pl['converged']}, "
          f"rel. L2 error {pl['error']:.2e}; split: neighbours {t['neighbours']:.2f}, "
          f"assembly {t['assembly']:.2f}, preconditioner {t['preconditioner']:.2f}, "
          f"solve {t['solve']:.2f} s")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    sizes = [(2, float(s)) for s in args.sizes.split(",") if s]
    sizes += [(3, float(s)) for s in args.sizes_3d.split(",") if s]
    with threadpool_limits(1):
        bw = copy_bandwidth()
        print(f"copy bandwidth {bw / 1e9:.1f} GB/s (warm np.copyto, read + write)")
        results = []
        for dim, n in sizes:
            out = bench_size(dim, n, args, bw)
            out["pipeline"]["preconditioner"] = args.best
            _print(out)
            results.append(out)
    two = [r for r in results if r["dim"] == 2]
    if len(two) >= 2:
        ns = np.array([r["n"] for r in two], dtype=float)
        ts = np.array([r["neighbours"] + r["assembly"] for r in two])
        slope = float(np.polyfit(np.log(ns), np.log(ts), 1)[0])
        span = f"{int(ns[0]):,}..{int(ns[-1]):,}"
        print(f"\nneighbours + assembly grow as n^{slope:.2f} over n = {span}")
    return 0
