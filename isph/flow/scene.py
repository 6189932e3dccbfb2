"""Scene: what a case declares, checked before a run starts.

A scene names its domain, particles and **effects** (the physics terms of
:mod:`isph.flow.physics`); effects it does not name are never built.  Scenes are
built in Python by the case scripts or from a plain mapping
(:meth:`Scene.from_dict`), where unknown keys fail with the list of valid ones.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import InputError
from ..geometry import SIDES
from ..kernels import KERNELS
from ..poisson.backends import get_backend
from ..poisson.defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER, SCENE_RTOL
from ..poisson.fallback import FallbackChain
from ..poisson.options import SolverOptions
from ..poisson.tolerance import AUTO
from ..shapes import Box, Shape, shape_from_dict
from .integrators import SCHEMES
from .solids import Solid

__all__ = [
    "FluidBlock",
    "OutputSettings",
    "ProjectionSettings",
    "Scene",
    "SolverSettings",
    "TimeSettings",
]


#: a box [lo, hi] of fluid on its own cell-centred lattice: the box shape
FluidBlock = Box


#: the scene's callables: named in its plain data, not stored
CALLABLES = ("initial_velocity", "initial_pressure", "initial_position")

#: the largest cfl a scene accepts: a step moves a particle by up to cfl h plus the
#: largest shift (0.25 dx), and a move of more than h is taken for a blow-up (at
#: cfl 1 a vortex broke down that way in its first steps)
MAX_CFL = 0.5


@dataclass
class TimeSettings:
    """End time and time-step limits.

    dt = min(cfl h / max|u|, viscous h^2 / nu, force sqrt(h / |a|), dt_max).
    ``scheme``: "ab2" (Adams-Bashforth 2 on the explicit terms, default) or "euler"
    (:data:`isph.flow.integrators.SCHEMES`).
    """

    t_end: float = 1.0
    cfl: float = 0.25
    viscous: float = 0.125
    force: float = 0.25
    dt_max: float = math.inf
    dt_min: float = 1e-12
    scheme: str = "ab2"


@dataclass
class SolverSettings:
    """The linear solve of the pressure system K dp = b.

    ``backend`` names who solves it (a name in :data:`isph.poisson.BACKENDS`:
    ``"isph"``, isph's own methods in this process (``"scipy"``, its older name, is
    accepted), or ``"petsc"``, PETSc's
    KSP through petsc4py); `method` and `preconditioner` are names that
    backend knows.  With scipy the preconditioner is built by the step and
    reused: rebuilt every `reuse_steps` steps, or when the pressure unknowns
    change; PETSc sets up its own preconditioner from the name in every
    solve, so `reuse_steps` does not apply to it.  ``fallback_chain``: the
    links tried, in order, when the requested solve fails (names as in
    :meth:`isph.poisson.fallback.FallbackChain.from_names`, the Krylov ones
    run on `backend`; ``()``: none, an unconverged solve is reported as it is).
    ``rtol``: the relative residual of the solve, or "auto" (the default): matched to
    the discretisation error from the last pressure field
    (:func:`isph.poisson.tolerance.step_rtol`).  Measured (``docs/bench/step.md``):
    the Taylor-Green error at nx 50 the same to three digits as with 1e-8, and the
    Lagrangian cavity's within its run-to-run spread.
    """

    method: str = DEFAULT_METHOD
    preconditioner: str = DEFAULT_PRECONDITIONER
    rtol: float | str = SCENE_RTOL
    maxiter: int | None = None
    reuse_steps: int = 10
    backend: str = "isph"
    fallback_chain: tuple[str, ...] = ("gmres+ilu", "direct")

    def __post_init__(self) -> None:
        if isinstance(self.fallback_chain, list):  # from JSON (Scene.from_dict)
            self.fallback_chain = tuple(self.fallback_chain)

    def chain(self) -> FallbackChain | None:
        """The fallback chain of `fallback_chain` (None when it is empty)."""
        return FallbackChain.from_names(self.fallback_chain) if self.fallback_chain else None

    def options(self, rtol: float) -> SolverOptions:
        """The solve's :class:`~isph.poisson.system.SolverOptions` at the resolved `rtol`
        (the Poisson API's one options object; ``reuse_steps`` stays the step's)."""
        return SolverOptions(method=self.method, preconditioner=self.preconditioner,
                             rtol=float(rtol), maxiter=self.maxiter, backend=self.backend,
                             fallback=self.chain())  # fmt: skip


@dataclass
class ProjectionSettings:
    """The projection (:mod:`isph.flow.projection`).

    ``form``: "incremental" (p^n carried, only the increment solved; Goda 1979),
    "standard" (Chorin's projection of u*) or "auto": standard in a wall-bounded
    scene without gravity, incremental otherwise.  Measured (``docs/projection.md``):
    with the incremental form a Lagrangian cavity's steady state moved by 50 % between
    cfl 0.2 and 0.05, with the standard form by under 10 %; without walls (Taylor-Green)
    the incremental form was the more accurate and the less dt-sensitive; and a
    pressure that balances gravity must be carried (K differs from Q, so a fluid at
    rest re-solved from p = 0 every step would drift).  ``weights``: the pair weights
    (:data:`isph.flow.projection.weights.PAIR_WEIGHTS`).  ``stabilisation``: theta of
    K = (1 - theta) Q + theta S, in [0, 1/2] (:mod:`isph.flow.projection.galerkin`), or
    "auto": ``CLOSED_THETA`` without a free surface (it leaves particle-scale
    divergence noise alone, which the exact projection dissipates) and
    ``SURFACE_THETA`` with one (theta >= 0.3 left a dam break's particles noisier
    than 0.1, and 0.01 its pressure; see ``docs/projection.md``).  ``carry``: the
    velocity gradient that carries the fields along a shift, "least_squares",
    "pairs" or "auto" (the first without a free surface, the second with one).
    ``operator``: how the step applies K
    (:data:`isph.flow.projection.pressure_operator.PRESSURE_OPERATORS`):
    "matrix_free" (from its factors, preconditioned by the AMG of the compact S) or
    "assembled" (K formed and preconditioned by itself: the reference).
    """

    form: str = "auto"
    weights: str = "bonet0"
    stabilisation: float | str = "auto"
    carry: str = "auto"
    operator: str = "matrix_free"

    CLOSED_THETA: ClassVar[float] = 0.4
    SURFACE_THETA: ClassVar[float] = 0.1
    CARRY_GRADIENTS: ClassVar[tuple[str, ...]] = ("auto", "least_squares", "pairs")

    def theta(self, free_surface: bool) -> float:
        """The blend theta of K for a scene with or without a free surface."""
        if self.stabilisation == "auto":
            return self.SURFACE_THETA if free_surface else self.CLOSED_THETA
        return float(self.stabilisation)

    def projection_form(self, gravity: bool, walls: bool) -> str:
        """The form, "incremental" or "standard", of a scene with or without gravity, walls."""
        if self.form == "auto":
            return "standard" if walls and not gravity else "incremental"
        return self.form

    def carry_gradient(self, free_surface: bool) -> str:
        """The velocity gradient that carries the fields along a shift
        (:func:`isph.flow.projection.step._carry_fields`)."""
        if self.carry == "auto":
            return "pairs" if free_surface else "least_squares"
        return self.carry


PROJECTION_FORMS = ("auto", "incremental", "standard")


@dataclass
class OutputSettings:
    """Where and how often a run writes (frames every `every` simulated seconds; 0: none).

    ``energy_residual``: the largest residual of the run's energy books (what their
    entries leave of the change of E, :mod:`isph.flow.energy`) relative to the scale
    of E (max |E| over the run) that the summary accepts; above it the summary says
    so (``energy["residual_exceeded"]``) and warns.  Complete books leave round-off
    (1e-15 relative: the dam break's 256 steps 5e-11 J of 2e4 J).
    """

    directory: str = "output"
    every: float = 0.0
    checkpoint_every: float = 0.0
    energy_residual: float = 1e-9


@dataclass
class Scene:
    """A case's declaration.

    Attributes
    ----------
    name : str
    dim : int
        2 or 3.
    dx : float
        Particle spacing.
    domain : (lo, hi)
        The box holding the particles (walls sit on its faces, periodic axes
        wrap around it).
    fluid : list of Shape
        The regions the fluid fills (:mod:`isph.shapes`): a box
        (:class:`FluidBlock`) on its own cell-centred lattice, any other shape on
        the domain's lattice lo + (k + 1/2) dx, the points inside it.
    walls : tuple of str
        Box faces that are solid walls ("x-", "x+", "y-", "y+", "z-", "z+").
    free_slip : tuple of str
        The walls among them with no shear stress (the others are no-slip).
    solids : list of Solid
        Solid bodies of any shape inside the domain (:mod:`isph.flow.solids`),
        filled with wall particles to ``wall_layers`` spacings below their surface.
    effects : dict
        Effect name -> parameters, e.g. ``{"viscosity": {"nu": 0.01}}``.
    kernel, h_factor : smoothing kernel and h / dx
    rho0 : reference density
    initial_position : callable, optional
        ``f(x) -> x'``: the fluid lattice moved to where the fluid starts (a smooth,
        volume-keeping map, e.g. a wave's surface; before the jitter).
    initial_velocity, initial_pressure : callable, optional
        ``f(x) -> v`` and ``f(x) -> p`` for the fluid particles (at their start).
    jitter : float
        Random displacement of the initial fluid lattice, up to +-jitter/2 dx
        on each axis (seeded, reproducible).
    """

    name: str
    dim: int
    dx: float
    domain: tuple[tuple[float, ...], tuple[float, ...]]
    fluid: list[Shape]
    walls: tuple[str, ...] = ()
    free_slip: tuple[str, ...] = ()
    solids: list[Solid] = field(default_factory=list)
    effects: dict[str, dict[str, Any]] = field(default_factory=dict)
    kernel: str = "quartic"
    h_factor: float = 1.3
    rho0: float = 1.0
    time: TimeSettings = field(default_factory=TimeSettings)
    solver: SolverSettings = field(default_factory=SolverSettings)
    projection: ProjectionSettings = field(default_factory=ProjectionSettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    initial_velocity: Callable[[np.ndarray], np.ndarray] | None = None
    initial_pressure: Callable[[np.ndarray], np.ndarray] | None = None
    initial_position: Callable[[np.ndarray], np.ndarray] | None = None
    jitter: float = 0.0
    wall_layers: int = 3

    @property
    def h(self) -> float:
        return self.h_factor * self.dx

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.domain[0], dtype=np.float64)

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.domain[1], dtype=np.float64)

    def check(self) -> Scene:
        """Check every field; raise :class:`InputError` naming the first bad one."""
        from .physics import PHYSICS
        from .projection.pressure_operator import PRESSURE_OPERATORS
        from .projection.weights import PAIR_WEIGHTS

        if self.dim not in (2, 3):
            raise InputError(f"scene.dim must be 2 or 3; got {self.dim!r}")
        lo, hi = self.lo, self.hi
        if lo.shape != (self.dim,) or hi.shape != (self.dim,) or not (hi > lo).all():
            raise InputError(f"scene.domain must be (lo, hi) with {self.dim} numbers, hi > lo")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise InputError(f"scene.domain must be finite; got lo = {lo}, hi = {hi}")
        _positive("scene.dx", self.dx)  # an infinite dx fails the domain test below
        if self.dx >= float((hi - lo).min()):
            raise InputError(
                f"scene.dx = {self.dx:g} is not smaller than the domain ({(hi - lo).min():g})"
            )
        _positive("scene.h_factor", self.h_factor)
        _positive("scene.rho0", self.rho0)
        if not (0.0 <= self.jitter <= 0.5):
            raise InputError(f"scene.jitter must be in [0, 0.5] (in dx); got {self.jitter!r}")
        KERNELS.get(self.kernel)
        bad = set(self.walls) - set(SIDES[: 2 * self.dim])
        if bad:
            raise InputError(
                f"scene.walls: unknown sides {sorted(bad)}; "
                f"valid: {', '.join(SIDES[: 2 * self.dim])}"
            )
        bad = set(self.free_slip) - set(self.walls)
        if bad:
            raise InputError(
                f"scene.free_slip: {sorted(bad)} are not walls; the walls are: "
                f"{', '.join(self.walls) or '(none)'}"
            )
        if not self.fluid:
            raise InputError("scene.fluid must hold at least one shape (a FluidBlock, ...)")
        for k, shape in enumerate(self.fluid):
            if not isinstance(shape, Shape) or shape.dim != self.dim:
                raise InputError(f"scene.fluid[{k}] must be a {self.dim}D shape; got {shape!r}")
            b_lo, b_hi = shape.bounds()
            if isinstance(shape, Box) and ((b_lo < lo - 1e-12).any() or (b_hi > hi + 1e-12).any()):
                raise InputError(f"scene.fluid[{k}] lies outside scene.domain")
            if (np.maximum(b_lo, lo) >= np.minimum(b_hi, hi)).any():
                raise InputError(f"scene.fluid[{k}] lies outside scene.domain")
        for k, solid in enumerate(self.solids):
            if not isinstance(solid, Solid):
                raise InputError(f"scene.solids[{k}] must be a Solid; got {solid!r}")
            solid.check(k, self.dim)
        for name, params in self.effects.items():
            PHYSICS.get(name).check(params, self)
        t = self.time
        _positive("scene.time.t_end", t.t_end)  # inf allowed: the caller stops the run
        for key, top in (("cfl", MAX_CFL), ("viscous", 1.0), ("force", 1.0)):
            value = getattr(t, key)
            if not (0 < value <= top):
                raise InputError(f"scene.time.{key} must be in (0, {top:g}]; got {value!r}")
        _positive("scene.time.dt_max", t.dt_max)
        SCHEMES.get(t.scheme)  # an unknown name lists the valid ones
        _positive("scene.time.dt_min", t.dt_min)
        s = self.solver
        get_backend(s.backend).check(s.method, s.preconditioner)
        if not (
            isinstance(s.fallback_chain, tuple)
            and all(isinstance(name, str) for name in s.fallback_chain)
        ):
            raise InputError(
                "scene.solver.fallback_chain must be a list of link names (e.g. "
                f"['gmres+ilu', 'direct']); got {s.fallback_chain!r}"
            )
        chain = s.chain()
        if chain is not None:
            chain.plan(s.method, s.preconditioner, s.maxiter, backend=s.backend)
        if s.rtol != AUTO and not (
            isinstance(s.rtol, numbers.Real) and not isinstance(s.rtol, bool) and 0 < s.rtol < 1
        ):
            raise InputError(f"scene.solver.rtol must be in (0, 1) or {AUTO!r}; got {s.rtol!r}")
        if s.maxiter is not None and s.maxiter < 1:
            raise InputError(f"scene.solver.maxiter must be >= 1; got {s.maxiter!r}")
        if not (isinstance(s.reuse_steps, int) and s.reuse_steps >= 1):
            raise InputError(
                f"scene.solver.reuse_steps must be an integer >= 1; got {s.reuse_steps!r}"
            )
        pr = self.projection
        if pr.form not in PROJECTION_FORMS:
            raise InputError(
                f"scene.projection.form must be one of {', '.join(PROJECTION_FORMS)}; "
                f"got {pr.form!r}"
            )
        PAIR_WEIGHTS.get(pr.weights)
        PRESSURE_OPERATORS.get(pr.operator)
        if pr.carry not in pr.CARRY_GRADIENTS:
            raise InputError(
                f"scene.projection.carry must be one of {', '.join(pr.CARRY_GRADIENTS)}; "
                f"got {pr.carry!r}"
            )
        if pr.stabilisation != "auto" and not (
            isinstance(pr.stabilisation, int | float) and 0 <= pr.stabilisation <= 0.5
        ):
            raise InputError(
                "scene.projection.stabilisation must be 'auto' or in [0, 1/2] (beyond 1/2 "
                f"the step may amplify); got {pr.stabilisation!r}"
            )
        if self.output.every < 0 or self.output.checkpoint_every < 0:
            raise InputError("scene.output.every and checkpoint_every must be >= 0")
        if not self.output.energy_residual > 0:
            raise InputError(
                f"scene.output.energy_residual must be > 0; got {self.output.energy_residual!r}"
            )
        return self

    # --- plain-data round trip ----------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (the initial-velocity callable is named, not stored)."""
        d = dataclasses.asdict(dataclasses.replace(self, fluid=[], solids=[]))
        d["fluid"] = [shape.to_dict() for shape in self.fluid]
        d["solids"] = [solid.to_dict() for solid in self.solids]
        for name in CALLABLES:
            d[name] = getattr(getattr(self, name), "__name__", None)
        return _jsonable(d)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scene:
        """Build and check a scene from a mapping; unknown keys are errors."""
        d = dict(_strict(_inf(data), cls, "scene"))
        for name in CALLABLES:
            d.pop(name, None)
        for key, sub in (
            ("time", TimeSettings),
            ("solver", SolverSettings),
            ("projection", ProjectionSettings),
            ("output", OutputSettings),
        ):
            if key in d:
                d[key] = sub(**_strict(d[key], sub, f"scene.{key}"))
        if "fluid" in d:
            d["fluid"] = [_fluid_shape(b, k) for k, b in enumerate(d["fluid"])]
        if "solids" in d:
            d["solids"] = [Solid.from_dict(b, k) for k, b in enumerate(d["solids"])]
        if "domain" in d:
            d["domain"] = (tuple(d["domain"][0]), tuple(d["domain"][1]))
        d["walls"] = tuple(d.get("walls", ()))
        d["free_slip"] = tuple(d.get("free_slip", ()))
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in d and _required(f)]
        if missing:
            raise InputError(f"scene is missing {missing}")
        return cls(**d).check()


def _fluid_shape(data: Any, k: int) -> Shape:
    """A fluid region from plain data: a shape mapping, or ``{"lo", "hi"}`` (a box,
    as scenes wrote them before shapes)."""
    if not isinstance(data, Mapping):
        raise InputError(f"scene.fluid[{k}] must be a mapping; got {type(data).__name__}")
    try:
        return shape_from_dict(data if "shape" in data else {"shape": "box", **data})
    except InputError as exc:
        raise InputError(f"scene.fluid[{k}]: {exc}") from None


def _required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _strict(data: Mapping[str, Any], cls: type, where: str) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError(f"{where} must be a mapping; got {type(data).__name__}")
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in valid]
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; valid keys are: {', '.join(valid)}")
    return data


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and value > 0 and not math.isnan(value)):
        raise InputError(f"{name} must be > 0; got {value!r}")


def _inf(obj: Any) -> Any:
    """Inverse of the JSON encoding of infinities ("inf")."""
    if isinstance(obj, Mapping):
        return {k: _inf(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_inf(v) for v in obj]
    return math.inf if obj == "inf" else obj


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and math.isinf(obj):
        return "inf"
    if callable(obj):
        return getattr(obj, "__name__", repr(obj))
    return obj
