"""Size: the default solver configuration up to 1e6 unknowns in 2D and 2e5 in 3D.

The default configuration is :func:`isph.poisson.solve_poisson`'s (brookshaw,
quartic kernel, QMR + Jacobi, rtol 1e-8) on the jittered unit box with a
Dirichlet surface; time per unknown is the total wall time (neighbours,
assembly, preconditioner and solve) over n.
"""

from __future__ import annotations

import time

from ...poisson import solve_poisson
from ...poisson.gallery import box_problem
from .base import Measurement, hard_case
from .checks import sound


def _size_case(dim: int, m: int) -> Measurement:
    p = box_problem(dim, m, disorder="jittered")
    t0 = time.perf_counter()
    res = solve_poisson(**p.arguments())
    seconds = time.perf_counter() - t0
    ok = res.converged and sound(res, 1e-8)
    stages = ("neighbours", "assembly", "preconditioner", "solve")
    split = ", ".join(f"{k} {res.timings[k]:.2f}" for k in stages)
    return Measurement(
        f"n = {p.n:,}: {res.iterations} its, {seconds:.1f} s, {1e6 * seconds / p.n:.1f} "
        f"us per unknown (s: {split}); residual {res.residual_norm:.1e}",
        bool(ok),
    )


@hard_case("2D, 1e6 unknowns", "scale",
           "default configuration, 1e6 particles in 2D: converged; time per unknown",
           full_only=True)  # fmt: skip
def large_2d(quick: bool) -> Measurement:
    return _size_case(2, 1000)


@hard_case("3D, 2e5 unknowns", "scale",
           "default configuration, 2e5 particles in 3D: converged; time per unknown",
           full_only=True)  # fmt: skip
def large_3d(quick: bool) -> Measurement:
    return _size_case(3, 58)


@hard_case("size, quick", "scale",
           "default configuration at 4e4 (2D) and 8e3 (3D) particles: converged; time per "
           "unknown (the full mode runs 1e6 and 2e5)")  # fmt: skip
def small_sizes(quick: bool) -> Measurement:
    a, b = _size_case(2, 200), _size_case(3, 20)
    return Measurement(f"2D {a.measured}; 3D {b.measured}", a.passed and b.passed)
