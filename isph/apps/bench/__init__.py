"""Benchmarks behind ``isph bench NAME``: baseline and candidate in one process.

:mod:`.poisson` (the Poisson pipeline against plain scipy references and the
bandwidth floor), :mod:`.step` (the simulator's time per step, split by stage),
:mod:`.peers` (the Taylor-Green step side by side with PySPH), :mod:`.petsc`
(isph's solvers against PETSc's) and :mod:`.krylov` (isph's Krylov loops against
scipy's).  Each module has ``add_arguments(parser)`` and
``run(args)``.
"""
