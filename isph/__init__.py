"""isph: incompressible SPH around a verified SPH pressure Poisson solver.

The public front door.  The package reads in data-flow order, one layer on
the ones before it: the foundation (``errors``, ``registry``, ``config``,
``arguments``), the discretisation (``kernels``, ``particles`` / ``geometry``,
``shapes``, ``neighbours``, ``operators``), ``poisson/`` (the linear solver), ``flow/`` (the
simulator: scene, physics, walls, projection step, time loop, driver), ``io/``
(what runs write) and ``apps/`` (the case scripts' runner, the scenes, the
``isph`` command, studies, stress suite, benchmarks, figures).

Names are resolved on first use (PEP 562), so ``import isph`` stays cheap and
importing one submodule does not import the others::

    import isph
    res = isph.solve_poisson(x, h, f, ...)        # isph.poisson.solve_poisson
    system = isph.poisson_system(x, ...)          # set up once, system.solve(f) many times
    sim = isph.Simulation(isph.Scene(...))
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("isph")
except PackageNotFoundError:  # run from a checkout without an install
    __version__ = "0+unknown"

#: public name -> the module that defines it
_EXPORTS = {
    "solve_poisson": "isph.poisson.problem",
    "poisson_system": "isph.poisson.problem",
    "PoissonSystem": "isph.poisson.system",
    "SolverOptions": "isph.poisson.system",
    "PoissonResult": "isph.poisson.result",
    "Scene": "isph.flow.scene",
    "Simulation": "isph.flow.simulation",
    "run_case": "isph.apps.case",
    # what a scene is written with
    "FluidBlock": "isph.flow.scene",
    "TimeSettings": "isph.flow.scene",
    "SolverSettings": "isph.flow.scene",
    "ProjectionSettings": "isph.flow.scene",
    "OutputSettings": "isph.flow.scene",
    "ParticleSet": "isph.particles",
    "Solid": "isph.flow.solids",
    "Box": "isph.shapes",
    "Sphere": "isph.shapes",
    "Cylinder": "isph.shapes",
    "HalfPlane": "isph.shapes",
    "Polygon": "isph.shapes",
    "TriangleMesh": "isph.shapes",
    "Union": "isph.shapes",
    "Intersection": "isph.shapes",
    "Difference": "isph.shapes",
    "SHAPES": "isph.shapes",
    # the registries: name -> implementation, errors list the valid names
    "KERNELS": "isph.kernels",
    "LAPLACIANS": "isph.poisson.laplacian",
    "SOLVERS": "isph.poisson.solvers",
    "PRECONDITIONERS": "isph.poisson.preconditioners",
    "BACKENDS": "isph.poisson.backends",
    "PHYSICS": "isph.flow.physics.base",
    "PAIR_WEIGHTS": "isph.flow.projection.weights",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value  # resolved once
        return value
    raise AttributeError(f"module 'isph' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
