"""``isph bench petsc``: the isph backend against PETSc, on 1 and on P MPI ranks.

For each 2D problem size (the manufactured Dirichlet problem on jittered
particles, the default Laplacian of :func:`isph.poisson.solve_poisson`):

* the baseline: ``solve_poisson`` with the isph backend, QMR and its best
  preconditioner (``--baseline``, AMG: the fastest at these sizes, see the
  README's study);
* PETSc's solvers x preconditioners (``--configs``: TFQMR and BiCGStab with
  GAMG and BoomerAMG) through ``solve_poisson(..., backend="petsc")``, in this
  process (1 rank) and under ``mpiexec -n P`` for each P of ``--ranks`` (each
  rank a process of its own, ``NUMBA_NUM_THREADS=1``);
* ``--probe`` configurations (Jacobi) at the sizes up to ``--probe-max``,
  which answer how plain Jacobi fares on SPH matrices.

Times are medians over ``--repeat`` rounds of the whole call and its stages
(neighbours, assembly, preconditioner set-up, solve); under MPI each is the
slowest rank's.  A round runs the MPI jobs, then in this process the baseline
and the 1-rank candidates, so that the load of a shared machine falls on all
of them alike.  Ratios are the baseline's time over the candidate's (> 1:
PETSc is faster).  BLAS runs on one thread.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
import warnings

import numpy as np

from ...config import one_blas_thread
from ...poisson import solve_poisson
from ...poisson.gallery import box_problem

__all__ = ["add_arguments", "measure", "run"]

#: stage of ``PoissonResult.timings`` -> column of the table
STAGES = {"neighbours": "neighbours", "assembly": "assembly", "preconditioner": "setup",
          "solve": "solve"}  # fmt: skip


CONFIGS = "qmr:amg,qmr:hypre,bicgstab:amg,bicgstab:hypre"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", default="1e5,1e6", help="2D particle counts (default 1e5,1e6)")
    p.add_argument("--ranks", default="2", help="MPI rank counts besides 1 (default 2; '' none)")
    p.add_argument("--repeat", type=int, default=3, help="rounds (each configuration's median)")
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument("--baseline", default="qmr:amg", help="isph method:preconditioner")
    p.add_argument("--configs", default=CONFIGS, help="PETSc method:preconditioner pairs "
                   "(isph's names: qmr = tfqmr, bicgstab = bcgs, amg = gamg)")  # fmt: skip
    p.add_argument("--probe", default="qmr:jacobi,bicgstab:jacobi", help="extra small-size pairs")
    p.add_argument("--probe-max", type=float, default=2e5, help="largest size for --probe")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)


def _pairs(text: str) -> list[tuple[str, str]]:
    return [tuple(c.split(":")) for c in text.split(",") if c]  # type: ignore[misc]


def _problem(n: float):
    return box_problem(2, max(4, round(math.sqrt(float(n)))), disorder="jittered")


def measure(problem, backend: str, method: str, preconditioner: str, rtol: float,
            repeat: int, barrier=None) -> dict:  # fmt: skip
    """Median wall time and stage times of `repeat` calls of ``solve_poisson``.

    `barrier` (MPI runs) lines the ranks up before each call.
    """
    walls, stages, res = [], {c: [] for c in STAGES.values()}, None
    for _ in range(repeat):
        if barrier is not None:
            barrier()
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = solve_poisson(
                **problem.arguments(), method=method, preconditioner=preconditioner, rtol=rtol,
                backend=backend,
            )  # fmt: skip
        walls.append(time.perf_counter() - t)
        for k, c in STAGES.items():
            stages[c].append(res.timings.get(k, 0.0))
    return {
        "backend": backend, "method": method, "preconditioner": preconditioner,
        "n": problem.n, "iterations": res.iterations, "converged": res.converged,
        "residual": res.residual_norm, "error": problem.error(res.u),
        "total": float(np.median(walls)), **{k: float(np.median(v)) for k, v in stages.items()},
    }  # fmt: skip


def _warm_up(configs, backend: str) -> None:
    """Numba caches, PETSc's set-up, BoomerAMG's first call: before any clock."""
    small = _problem(400)
    for method, pc in configs:
        measure(small, backend, method, pc, 1e-6, 1)


def _worker(args: argparse.Namespace) -> int:
    """Under mpiexec: every rank measures, rank 0 prints one JSON line per result."""
    from petsc4py import PETSc

    mpi = PETSc.COMM_WORLD.tompi4py()
    configs = _pairs(args.configs)
    with one_blas_thread():
        _warm_up(configs, "petsc")
        for n in (float(s) for s in args.sizes.split(",")):
            p = _problem(n)
            for method, pc in configs:
                row = measure(p, "petsc", method, pc, args.rtol, args.repeat, mpi.Barrier)
                slowest = {k: mpi.allreduce(row[k], op=_max()) for k in ("total", *STAGES.values())}
                if mpi.rank == 0:
                    print(json.dumps({**row, **slowest, "ranks": mpi.size}), flush=True)
    return 0


def _max():
    from mpi4py import MPI

    return MPI.MAX


def _mpi_rows(ranks: int, sizes: list[float], configs, args) -> list[dict]:
    """Run the worker under ``mpiexec -n ranks``; its rows (empty if mpiexec is missing)."""
    if shutil.which("mpiexec") is None:
        print(f"  (mpiexec not found: no {ranks}-rank runs)")
        return []
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")  # fmt: skip
    cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "isph.apps.cli", "bench", "petsc",
           "--worker", "--sizes", ",".join(str(s) for s in sizes), "--repeat", "1",
           "--rtol", str(args.rtol), "--configs", ",".join(f"{m}:{q}" for m, q in configs),
           ]  # fmt: skip
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        print(f"  ({ranks}-rank run failed: {out.stderr.strip()[-400:]})")
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def _print(rows: list[dict], baseline: dict) -> None:
    print(f"\n== n = {baseline['n']:,} particles (2D, brookshaw, Dirichlet, jittered), "
          f"rtol = {baseline['rtol']:g} ==")  # fmt: skip
    head = (f"{'backend':7s} {'ranks':>5s} {'method + preconditioner':24s} {'iters':>6s} "
            f"{'neigh':>7s} {'assem':>7s} {'setup':>7s} {'solve':>7s} {'total':>7s} "
            f"{'x total':>8s} {'x setup+solve':>13s}  note")  # fmt: skip
    print(head)
    print("-" * len(head))
    base_solve = baseline["setup"] + baseline["solve"]
    for r in [baseline, *rows]:
        solve = r["setup"] + r["solve"]
        name = f"{r['method']} + {r['preconditioner_name']}"
        note = "" if r["converged"] else f"NOT converged (residual {r['residual']:.1e})"
        print(f"{r['backend']:7s} {r['ranks']:5d} {name:24s} {r['iterations']:6d} "
              f"{r['neighbours']:7.2f} {r['assembly']:7.2f} {r['setup']:7.2f} "
              f"{r['solve']:7.2f} {r['total']:7.2f} {baseline['total'] / r['total']:7.2f}x "
              f"{base_solve / solve:12.2f}x  {note}")  # fmt: skip


#: PETSc's names of isph's, for the table
_PETSC_NAMES = {"qmr": "tfqmr", "bicgstab": "bcgs", "amg": "gamg", "hypre": "boomeramg"}


def _label(row: dict, ranks: int) -> dict:
    petsc = row["backend"] == "petsc"
    name = (lambda s: _PETSC_NAMES.get(s, s)) if petsc else (lambda s: s)
    return {**row, "ranks": ranks, "method": name(row["method"]),
            "preconditioner_name": name(row["preconditioner"])}  # fmt: skip


def _round(args, problems: dict, configs, probes) -> list[dict]:
    """One run of everything: the MPI jobs, then the baseline and the 1-rank candidates."""
    rows = []
    for ranks in (int(r) for r in args.ranks.split(",") if r):
        rows += [_label(r, ranks) for r in _mpi_rows(ranks, list(problems), configs, args)]
    method, pc = args.baseline.split(":")
    with one_blas_thread():
        for n, p in problems.items():
            rows.append(_label(measure(p, "isph", method, pc, args.rtol, 1), 1))
            extra = probes if n <= args.probe_max else []
            rows += [_label(measure(p, "petsc", m, q, args.rtol, 1), 1) for m, q in configs + extra]
    return rows


def _medians(rounds: list[list[dict]]) -> list[dict]:
    """Each configuration's median over the rounds (iterations: the largest)."""
    groups: dict[tuple, list[dict]] = {}
    for row in (r for rows in rounds for r in rows):
        key = (row["n"], row["backend"], row["ranks"], row["method"], row["preconditioner"])
        groups.setdefault(key, []).append(row)
    out = []
    for rows in groups.values():
        med = {k: float(np.median([r[k] for r in rows])) for k in ("total", *STAGES.values())}
        out.append({**rows[0], **med, "iterations": max(r["iterations"] for r in rows),
                    "converged": all(r["converged"] for r in rows),
                    "residual": max(r["residual"] for r in rows), "runs": len(rows)})  # fmt: skip
    return out


def run(args: argparse.Namespace) -> int:
    if args.worker:
        return _worker(args)
    sizes = [float(s) for s in args.sizes.split(",") if s]
    configs, probes = _pairs(args.configs), _pairs(args.probe)
    print(f"isph bench petsc: sizes {args.sizes}, ranks 1,{args.ranks}, {args.repeat} rounds "
          f"(times in s, medians; x = baseline time / this time); {_load()}")  # fmt: skip
    problems = {float(n): _problem(n) for n in sizes}
    with one_blas_thread():
        _warm_up([tuple(args.baseline.split(":"))], "isph")
        _warm_up(configs + probes, "petsc")
    # rounds interleave the baseline and the candidates, so the load of a shared
    # machine falls on both alike
    rounds = [_round(args, problems, configs, probes) for _ in range(args.repeat)]
    rows = _medians(rounds)
    for p in problems.values():
        here = [r for r in rows if r["n"] == p.n]
        base = next(r for r in here if r["backend"] == "isph")
        others = sorted((r for r in here if r is not base), key=lambda r: r["ranks"])
        _print(others, {**base, "rtol": args.rtol})
    print(f"\n{_load()}")
    return 0


def _load() -> str:
    """The machine's load: the other work the timings shared the cores with."""
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"
