"""The one default solver configuration of isph, chosen from the studies' findings.

``solve_poisson``, ``solve`` and :class:`isph.flow.scene.SolverSettings` (the
simulator's pressure solve) take its method and preconditioner.  The scenes solve
to ``rtol = "auto"``; ``solve_poisson`` and ``solve`` keep ``rtol = 1e-8`` (a matrix
alone carries no error estimate, and the estimate of ``solve_poisson``'s points
and data still overflows on data of size 1e+-200 and moves under a 1e10 scaling of
the domain: measured when it was tried as the default, 5 tests of the Poisson
suite's scaling and extreme-data cases failed), so "auto" there is asked for.

* QMR: the default the project is built around; on the symmetric (up to row signs)
  systems here it runs its sign-symmetric form, one product and one preconditioner
  solve an iteration, as CG does.
* AMG (smoothed aggregation): its iterations grow like n^0.1 against Jacobi's
  n^0.46, fastest in 2D from n = 16,641 and at the 1e6-unknown stress row
  (``docs/accuracy.md``; Jacobi wins on small 3D problems, where a solve takes
  milliseconds either way).
* ``rtol = "auto"`` (the scenes): the tolerance matched to the discretisation
  error (:mod:`isph.poisson.tolerance`); 1e-8 was 100-100,000 times tighter than
  the error needed, and auto kept every study error within 1.1 % of 1e-8's.
"""

from __future__ import annotations

__all__ = ["DEFAULT_METHOD", "DEFAULT_PRECONDITIONER", "DEFAULT_RTOL", "SCENE_RTOL"]

DEFAULT_METHOD = "qmr"
DEFAULT_PRECONDITIONER = "amg"
DEFAULT_RTOL = 1e-8  # solve_poisson and solve
SCENE_RTOL = "auto"  # the simulator's pressure solve
