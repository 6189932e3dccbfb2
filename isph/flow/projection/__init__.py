"""The projection step of incompressible SPH: adjoint pair operators and an exact projection.

Data flow: pair weights (:mod:`.weights`) -> the pressure space (:mod:`.pressure_space`)
-> the projection operators (:mod:`.galerkin`, closed domains in :mod:`.gauge`) -> one
step (:mod:`.step`), with its step-to-step memory in :mod:`.state`.
"""

from .active import active_particles
from .galerkin import Projection, build_projection
from .state import PreconditionerCache, StepState
from .step import (
    MIN_WALL_GAP,
    STAGES,
    StepContext,
    StepOperators,
    StepRecord,
    advance,
    ghost_field,
    projection_form,
    step_operators,
    time_step,
    wrap,
)
from .weights import PAIR_WEIGHTS

__all__ = [
    "MIN_WALL_GAP",
    "PAIR_WEIGHTS",
    "STAGES",
    "PreconditionerCache",
    "Projection",
    "StepContext",
    "StepOperators",
    "StepRecord",
    "StepState",
    "active_particles",
    "advance",
    "build_projection",
    "ghost_field",
    "projection_form",
    "step_operators",
    "time_step",
    "wrap",
]
