"""``isph bench krylov``: isph's Krylov loops against scipy's on the step's pressure systems.

For each scene (the Lagrangian cavity, Taylor-Green, the 2D dam break; ``--nx``) the
pressure system of a step, K dp = b, is captured as the step solves it
(:func:`isph.flow.projection.step_operators`: the matrix-free K with its closed groups
pinned; as right-hand side the tested divergence of the velocities, with 1e-3 of its
size of seeded noise so that no solve starts converged, made compatible by the pin),
with the step's preconditioner (the AMG of the compact S).  Every method both libraries
have (cg, gmres, bicgstab, qmr) then solves it ``--repeat`` times with isph's loop
(:func:`isph.poisson.solve`) and with scipy's (:mod:`scipy.sparse.linalg`), the two
alternating and their order reversed every round,
on the same operator and the same preconditioner object, to the same relative residual
``--rtol``.  Reported: median times, iterations, the true relative residual each
reached, and scipy's time over isph's (above 1: isph's loop is faster).  GMRES restarts
after 30 in both; scipy's QMR is given the preconditioner as M1 (M2 the identity).
BLAS runs on one thread.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import numpy as np
import scipy.sparse.linalg as spla

from ...config import one_blas_thread
from ...flow.projection import step_operators
from ...flow.projection.gauge import pin
from ...flow.simulation import Simulation
from ...poisson import PRECONDITIONERS, solve
from ..scenes import cavity, dam_break, taylor_green

__all__ = ["METHODS", "add_arguments", "compare", "pressure_system", "run"]

#: the methods both libraries have, and scipy's call of each: f(A, b, M, rtol, count)
METHODS: dict[str, Callable] = {
    "cg": lambda A, b, M, rtol, cb: spla.cg(A, b, rtol=rtol, M=M, callback=cb, maxiter=5000),
    "gmres": lambda A, b, M, rtol, cb: spla.gmres(
        A, b, rtol=rtol, M=M, restart=30, callback=cb, callback_type="pr_norm", maxiter=200
    ),
    "bicgstab": lambda A, b, M, rtol, cb: spla.bicgstab(
        A, b, rtol=rtol, M=M, callback=cb, maxiter=5000
    ),
    "qmr": lambda A, b, M, rtol, cb: spla.qmr(
        A, b, rtol=rtol, M1=M, M2=_identity(b.size), callback=cb, maxiter=5000
    ),
}

SCENES = {
    "cavity": lambda nx: cavity.make_scene(nx, 100.0, 1e9),
    "taylor-green": lambda nx: taylor_green.make_scene(nx, 100.0, 1e9),
    "dam break": lambda nx: dam_break.make_scene(nx, 1e9),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--nx", type=int, default=50, help="particles across (default 50)")
    p.add_argument("--steps", type=int, default=5, help="steps run before the capture")
    p.add_argument("--repeat", type=int, default=7, help="solves per side (median)")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative residual of every solve")
    p.add_argument("--out", default=None, help="also write the table to this file")


def _identity(n: int) -> spla.LinearOperator:
    return spla.LinearOperator((n, n), matvec=lambda x: x, rmatvec=lambda x: x, dtype=float)


def pressure_system(scene, steps: int):
    """(K pinned, b, the AMG preconditioner) of the step after `steps` steps of `scene`."""
    sim = Simulation(scene)
    for _ in range(steps):
        sim.step()
    dt = sim.records[-1].dt
    _, ops, data = step_operators(sim.particles, sim.scene, sim.physics, sim.t, dt,
                                  sim.step_state)  # fmt: skip
    K = ops.projection.K
    b = ops.projection.divergence(sim.particles.v[ops.projection.fluid], data)
    b = b + 1e-3 * np.abs(b).max() * np.random.default_rng(0).standard_normal(b.size)
    Kp, bp = pin(K, b, ops.groups)
    M = PRECONDITIONERS.get("amg")(Kp.approximation())
    return Kp, bp, M


def _as_scipy(K, M) -> tuple[spla.LinearOperator, spla.LinearOperator]:
    n = K.shape[0]
    A = spla.LinearOperator((n, n), matvec=lambda x: K @ x, rmatvec=lambda x: K @ x, dtype=float)
    P = spla.LinearOperator((n, n), matvec=M.matvec, rmatvec=M.rmatvec, dtype=float)
    return A, P


def compare(K, b, M, method: str, rtol: float, repeat: int) -> dict:
    """Median time, iterations and true residual of isph's and scipy's `method`,
    alternating; ``ratio`` = scipy's median time / isph's."""
    A, P = _as_scipy(K, M)
    norm_b = float(np.linalg.norm(b))
    sides: dict[str, dict[str, list]] = {
        side: {"t": [], "it": [], "res": []} for side in ("isph", "scipy")
    }

    def ours():
        r = solve(K, b, method=method, preconditioner=M, rtol=rtol,
                  **({"restart": 30} if method == "gmres" else {}))  # fmt: skip
        return r.x, r.iterations

    def theirs():
        count = [0]

        def cb(_):
            count[0] += 1

        x, _ = METHODS[method](A, b, P, rtol, cb)
        return x, count[0]

    runs = {"isph": ours, "scipy": theirs}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(repeat + 1):  # the first round warms up (numba, caches)
            for side in ("isph", "scipy") if k % 2 == 0 else ("scipy", "isph"):
                t0 = time.perf_counter()
                x, iterations = runs[side]()
                elapsed = time.perf_counter() - t0
                if k == 0:
                    continue
                sides[side]["t"].append(elapsed)
                sides[side]["it"].append(iterations)
                sides[side]["res"].append(float(np.linalg.norm(b - K @ x)) / norm_b)
    out = {"method": method}
    for side, acc in sides.items():
        out[f"{side}_ms"] = 1e3 * float(np.median(acc["t"]))
        out[f"{side}_iterations"] = float(np.median(acc["it"]))
        out[f"{side}_residual"] = float(np.max(acc["res"]))
    out["ratio"] = out["scipy_ms"] / out["isph_ms"]
    return out


def run(args: argparse.Namespace) -> int:
    lines = [
        f"# isph bench krylov --nx {args.nx} --steps {args.steps} --repeat {args.repeat} "
        f"--rtol {args.rtol:g} (medians; 1 BLAS thread; scipy / isph > 1: isph faster)",
        f"{'scene':14s} {'n':>6s} {'method':9s} {'isph ms':>9s} {'scipy ms':>9s} {'ratio':>6s} "
        f"{'isph it':>8s} {'scipy it':>8s} {'isph res':>9s} {'scipy res':>9s}",
    ]
    print("\n".join(lines), flush=True)
    with one_blas_thread():
        for name, make in SCENES.items():
            K, b, M = pressure_system(make(args.nx), args.steps)
            for method in METHODS:
                r = compare(K, b, M, method, args.rtol, args.repeat)
                line = (f"{name:14s} {K.shape[0]:6d} {method:9s} {r['isph_ms']:9.2f} "
                        f"{r['scipy_ms']:9.2f} {r['ratio']:6.2f} {r['isph_iterations']:8.0f} "
                        f"{r['scipy_iterations']:8.0f} {r['isph_residual']:9.1e} "
                        f"{r['scipy_residual']:9.1e}")  # fmt: skip
                print(line, flush=True)
                lines.append(line)
    if args.out:
        with open(args.out, "w") as f:
            f.write("\n".join(lines) + "\n")
    return 0
