"""Term base class, parameter declarations and the per-scene Physics container."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ...errors import InputError
from ...particles import ParticleSet
from ...registry import Registry
from .memory import ParticleMemory

if TYPE_CHECKING:
    from ..projection.context import StepContext
    from ..scene import Scene
    from ..solids import Solid
    from .free_surface import Surface
    from .open_boundaries import Exchange

__all__ = ["HOOKS", "PHYSICS", "Param", "Physics", "Term"]

#: every hook a term may implement (a method of :class:`Term`), in the order a step
#: calls them; a term provides the hooks it overrides
HOOKS = (
    "periodic_axes",
    "set_wall_velocity",
    "wall_velocity",
    "surface",
    "surface_stress",
    "body_force",
    "acceleration",
    "divergence_source",
    "dt_limit",
    "shift",
    "fixed_frame",
    "place_solids",
    "exchange",
)


@dataclass(frozen=True)
class Param:
    """A term parameter: default (None: required), validity check, its meaning and
    its units (SI, in the scene's units; "" for a number without or a name)."""

    default: Any
    check: Callable[[Any, Scene], bool]
    meaning: str
    units: str = ""


class Term:
    """Base class of a physics term.

    Subclasses set ``NAME``, ``PARAMS`` (name -> :class:`Param`) and a docstring
    with the formula and its reference, and override the hook methods below they
    provide: ``HOOKS`` is derived from what they override (never written by hand),
    and :class:`Physics` asks a hook only of the terms that provide it.  Every
    hook of a step takes that step's :class:`~isph.flow.projection.context.StepContext`.
    """

    NAME: ClassVar[str] = ""
    PARAMS: ClassVar[dict[str, Param]] = {}
    #: the hooks the class overrides (set for every subclass, :meth:`__init_subclass__`)
    HOOKS: ClassVar[tuple[str, ...]] = ()
    #: hooks asked only when some term of the scene provides another (hook -> hook)
    NEEDS: ClassVar[dict[str, str]] = {}
    #: what a ``divergence_source`` term's divergence moves: "velocity" or "positions"
    source_on: str = "velocity"
    #: the relative residual a "positions" source's solve needs (0: the pressure solve's)
    source_rtol: float = 0.0
    #: the kinematic viscosity the term applies (forces and time-step limits read the
    #: sum over the scene's terms, :attr:`Physics.viscosity`)
    nu: float = 0.0
    #: a "positions" source's memory of its move's potential psi, by particle: the warm
    #: start of its next solve, which the step reads and keeps (None: no memory)
    potential: ParticleMemory | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.HOOKS = tuple(h for h in HOOKS if getattr(cls, h) is not getattr(Term, h))

    # --- the hooks (a term overrides those it provides) ----------------------------
    def periodic_axes(self) -> np.ndarray:
        """Mask (dim,) of the axes the term makes periodic."""
        raise self._not_provided("periodic_axes")

    def set_wall_velocity(self, ps: ParticleSet, t: float) -> None:
        """Give the term's wall particles their velocity at time t (before a run's
        first step; in place on ``ps.v``)."""
        raise self._not_provided("set_wall_velocity")

    def wall_velocity(self, ctx: StepContext) -> None:
        """Set the term's wall particles' velocities at t + dt on ``ctx.particles`` and
        their accelerations (and displacements, if they move) in `ctx`."""
        raise self._not_provided("wall_velocity")

    def surface(self, ctx: StepContext) -> Surface:
        """The free surface of this step."""
        raise self._not_provided("surface")

    def surface_stress(self, ctx: StepContext) -> np.ndarray:
        """A normal stress (n,) the free-surface particles carry, as a pressure."""
        raise self._not_provided("surface_stress")

    def body_force(self) -> np.ndarray:
        """A uniform body force (dim,), which the wall pressures balance."""
        raise self._not_provided("body_force")

    def acceleration(self, ctx: StepContext) -> np.ndarray:
        """The non-pressure acceleration (n, d) of every particle (the predictor)."""
        raise self._not_provided("acceleration")

    def divergence_source(self, ctx: StepContext) -> np.ndarray:
        """V_i times the divergence (n,) asked of the velocity or of a move of the
        particles (:attr:`source_on`)."""
        raise self._not_provided("divergence_source")

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        """The largest stable time step of the term."""
        raise self._not_provided("dt_limit")

    def shift(self, ctx: StepContext) -> np.ndarray:
        """Particle shifts (n, d) after the projection."""
        raise self._not_provided("shift")

    def fixed_frame(self) -> bool:
        """Whether the term holds the particles where they are (an Eulerian frame)."""
        raise self._not_provided("fixed_frame")

    def place_solids(self, solids: list[Solid], t: float) -> list[Solid]:
        """`solids` with those the term moves where they are at time t.  A term that
        provides it answers :meth:`moved_solids` and :meth:`solid_velocity` too."""
        raise self._not_provided("place_solids")

    def moved_solids(self) -> set[int]:
        """The indices of the scene's solids the term moves (with ``place_solids``)."""
        return set()

    def solid_velocity(self, k: int, x: np.ndarray, t: float) -> np.ndarray | None:
        """Solid k's rigid velocity at points x (n, d) at time t (None: the term does
        not move it; with ``place_solids``)."""
        return None

    # --- the term's own memory (checkpoints gather it: Physics.state_dict) ----------
    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The term's memory as (arrays, JSON-able meta): its :attr:`potential`."""
        return self.potential.state_dict() if self.potential is not None else ({}, {})

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        if self.potential is not None:
            self.potential.load_state_dict(arrays, meta)

    def permute(self, order: np.ndarray) -> None:
        """Relabel the memory after the run's particles were put in `order`."""
        if self.potential is not None:
            self.potential.permute(order)

    def exchange(self, ps: ParticleSet, t: float) -> Exchange:
        """After a step: particles that enter and leave the fluid through open
        boundaries (in place on `ps`).  A term that provides it answers
        :meth:`open_sides`, :meth:`buffer_particles`, :meth:`buffer_rows` and
        :meth:`outflow_rows` too."""
        raise self._not_provided("exchange")

    def open_sides(self) -> dict[str, float]:
        """The domain faces the term opens, with the depth of their buffers (with
        ``exchange``): the walls beside them run on through the buffers."""
        return {}

    def buffer_particles(self) -> list[tuple[np.ndarray, int, int]]:
        """(points, kind, wall label) blocks of particles to build (with ``exchange``)."""
        return []

    def buffer_rows(self, ps: ParticleSet) -> np.ndarray:
        """The term's boundary particles, data without ghost fits (with ``exchange``)."""
        return np.zeros(ps.n, dtype=bool)

    def outflow_rows(self, ps: ParticleSet) -> np.ndarray:
        """The boundary particles whose velocity takes the closed problem's flux
        correction (with ``exchange``)."""
        return np.zeros(ps.n, dtype=bool)

    def pressure_rows(self, ps: ParticleSet) -> np.ndarray:
        """The boundary particles at p = 0 (a pressure outflow; with ``exchange``)."""
        return np.zeros(ps.n, dtype=bool)

    def _not_provided(self, hook: str) -> NotImplementedError:
        return NotImplementedError(f"effect {self.NAME!r} does not provide the hook {hook!r}")

    def __init__(self, scene: Scene, **params: Any) -> None:
        self.scene = scene
        self.params = self.check(params, scene)

    def bind(self, physics: Physics) -> None:
        """What the term asks of the scene's other terms, once all are built (asked of
        what they provide, never of their names, which have aliases)."""

    @classmethod
    def check(cls, params: dict[str, Any] | None, scene: Scene) -> dict[str, Any]:
        """Fill defaults and check; errors name the effect and the parameter."""
        params = dict(params or {})
        unknown = [k for k in params if k not in cls.PARAMS]
        if unknown:
            raise InputError(
                f"effect {cls.NAME!r}: unknown parameter {unknown[0]!r}; "
                f"valid: {', '.join(cls.PARAMS) or '(none)'}"
            )
        out = {}
        for key, spec in cls.PARAMS.items():
            if key not in params and spec.default is None:
                raise InputError(f"effect {cls.NAME!r} needs parameter {key!r} ({spec.meaning})")
            value = params.get(key, spec.default)
            try:
                ok = spec.check(value, scene)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InputError(
                    f"effect {cls.NAME!r}: parameter {key} = {value!r} is invalid ({spec.meaning})"
                )
            out[key] = value
        return out


PHYSICS: Registry[type[Term]] = Registry("effect")


def register(cls: type[Term], *aliases: str) -> type[Term]:
    """Add a term class under its NAME (and aliases)."""
    for name in (cls.NAME, *aliases):
        PHYSICS.add(name, cls)
    return cls


class Physics:
    """The terms a scene names, and what the step asks of them: one method per hook
    (:data:`HOOKS`), each over the terms that declare it, so the step never looks a
    hook up by name and calls nothing a named term does not provide."""

    def __init__(self, scene: Scene) -> None:
        self.terms: dict[str, Term] = {
            name: PHYSICS.get(name)(scene, **(params or {}))
            for name, params in scene.effects.items()
        }
        self._hooks: dict[str, list[Term]] = {
            hook: [t for t in self.terms.values() if hook in t.HOOKS] for hook in HOOKS
        }
        # a hook that needs another no term provides is never asked (Term.NEEDS)
        self._hooks = {hook: [t for t in terms if self.asks(t, hook)]
                       for hook, terms in self._hooks.items()}  # fmt: skip
        for term in self.terms.values():
            term.bind(self)

    def provides(self, hook: str) -> bool:
        """Whether some named term implements `hook` (a name in :data:`HOOKS`)."""
        return bool(self._hooks[hook])

    def asks(self, term: Term, hook: str) -> bool:
        """Whether the step asks `term` its `hook`: always, unless the term says the hook
        needs another one (:attr:`Term.NEEDS`) that no term of the scene provides."""
        need = term.NEEDS.get(hook)
        return need is None or self.provides(need)

    @property
    def fixed_frame(self) -> bool:
        """The particles do not move (an Eulerian frame)."""
        return any(term.fixed_frame() for term in self._hooks["fixed_frame"])

    @property
    def viscosity(self) -> float:
        """The kinematic viscosity the scene's terms apply (0 without one)."""
        return float(sum(t.nu for t in self.terms.values()))

    @property
    def free_surface(self) -> bool:
        return self.provides("surface")

    @property
    def shifting(self) -> bool:
        return self.provides("shift")

    def periodic_axes(self, dim: int) -> np.ndarray:
        """Mask of the axes some term makes periodic (all False without one)."""
        mask = np.zeros(dim, dtype=bool)
        for term in self._hooks["periodic_axes"]:
            mask |= term.periodic_axes()
        return mask

    def set_wall_velocities(self, ps: ParticleSet, t: float) -> None:
        """Give the moving walls their velocity at time t."""
        for term in self._hooks["set_wall_velocity"]:
            term.set_wall_velocity(ps, t)

    def wall_velocity(self, ctx: StepContext) -> None:
        """Wall velocities and accelerations at t + dt into `ctx` (in place)."""
        for term in self._hooks["wall_velocity"]:
            term.wall_velocity(ctx)

    def place_solids(self, solids: list[Solid], t: float) -> list[Solid]:
        """The scene's solids where they are at time t (as given without moving ones)."""
        for term in self._hooks["place_solids"]:
            solids = term.place_solids(solids, t)
        return solids

    def moving_solids(self) -> set[int]:
        """The indices of the scene's solids that some term moves."""
        return {k for term in self._hooks["place_solids"] for k in term.moved_solids()}

    def solid_velocity(self, k: int, x: np.ndarray, t: float) -> np.ndarray:
        """The velocity of solid k at points x (n, d) at time t (zero unless it moves)."""
        for term in self._hooks["place_solids"]:
            v = term.solid_velocity(k, x, t)
            if v is not None:
                return v
        return np.zeros_like(x)

    def surface(self, ctx: StepContext) -> Surface | None:
        """The free surface of this step (:class:`~isph.flow.physics.free_surface.Surface`),
        None without a free-surface term."""
        found = None
        for term in self._hooks["surface"]:
            found = term.surface(ctx)
        return found

    def surface_stress(self, ctx: StepContext) -> np.ndarray | None:
        """The sum of the terms' normal stresses at the free-surface particles (n,;
        None without one): the pressure the stress-free surface condition
        -p + sigma_nn = 0 asks there besides the level's."""
        terms = self._hooks["surface_stress"]
        if not terms:
            return None
        return sum(term.surface_stress(ctx) for term in terms)

    def body_force(self, dim: int) -> np.ndarray:
        """The uniform body force (zero without one)."""
        out = np.zeros(dim)
        for term in self._hooks["body_force"]:
            out = out + term.body_force()
        return out

    def accelerations(self, ctx: StepContext) -> dict[str, np.ndarray]:
        """Each named term's non-pressure acceleration of every particle, by name
        (the energy books take each one's work)."""
        return {name: self.terms[name].acceleration(ctx)
                for name in self.names_providing("acceleration")}  # fmt: skip

    def names_providing(self, hook: str) -> list[str]:
        """The names of the terms that implement `hook`."""
        having = {id(t) for t in self._hooks[hook]}
        return [name for name, term in self.terms.items() if id(term) in having]

    def divergence_source(self, ctx: StepContext, on: str) -> np.ndarray | None:
        """The sum of the named divergence sources of every particle that act `on`
        "velocity" (V_i div u_i asked of the projection) or "positions" (V_i div dx_i
        asked of a move of the particles), None without one."""
        terms = self._source_terms(on)
        if not terms:
            return None
        out = np.zeros(ctx.particles.n)
        for term in terms:
            out += term.divergence_source(ctx)
        return out

    def position_sources(self) -> list[Term]:
        """The divergence sources that move the particles alone: the step solves each
        one's move on its own (to its ``source_rtol``, from its :attr:`Term.potential`)."""
        return self._source_terms("positions")

    def _source_terms(self, on: str) -> list[Term]:
        return [t for t in self._hooks["divergence_source"] if t.source_on == on]

    def dt_limit(self, scene: Scene, ps: ParticleSet) -> float:
        """The smallest of the terms' stable time steps (inf without one)."""
        return min((term.dt_limit(scene, ps) for term in self._hooks["dt_limit"]),
                   default=math.inf)  # fmt: skip

    def shift(self, ctx: StepContext) -> np.ndarray | None:
        """The sum of the named shifts of every particle, None without shifting."""
        if not self.shifting:
            return None
        out = np.zeros_like(ctx.particles.x)
        for term in self._hooks["shift"]:
            out += term.shift(ctx)
        return out

    def open_sides(self) -> dict[str, float]:
        """The domain faces open boundaries open, with their buffers' depths."""
        return {s: depth for term in self._hooks["exchange"]
                for s, depth in term.open_sides().items()}  # fmt: skip

    def buffer_particles(self) -> list[tuple[np.ndarray, int, int]]:
        """The open boundaries' particle blocks to build (points, kind, wall label)."""
        return [b for term in self._hooks["exchange"] for b in term.buffer_particles()]

    def buffer_rows(self, ps: ParticleSet) -> np.ndarray | None:
        """The open boundaries' particles (None without open boundaries)."""
        return self._open_rows("buffer_rows", ps)

    def outflow_rows(self, ps: ParticleSet) -> np.ndarray | None:
        """The outflow particles that take the flux correction (None without)."""
        return self._open_rows("outflow_rows", ps)

    def pressure_rows(self, ps: ParticleSet) -> np.ndarray | None:
        """The boundary particles at p = 0 of pressure outflows (None without)."""
        return self._open_rows("pressure_rows", ps)

    def _open_rows(self, which: str, ps: ParticleSet) -> np.ndarray | None:
        """The union over the open-boundary terms of their rows `which` (None without)."""
        terms = self._hooks["exchange"]
        if not terms:
            return None
        return np.logical_or.reduce([getattr(term, which)(ps) for term in terms])

    def exchange(self, ps: ParticleSet, t: float) -> list[Exchange]:
        """Every open boundary's exchange after a step (empty without one)."""
        return [term.exchange(ps, t) for term in self._hooks["exchange"]]

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The terms' memories: arrays ``<name>.<key>``, meta by term name."""
        arrays: dict[str, np.ndarray] = {}
        meta: dict[str, Any] = {}
        for name, term in self.terms.items():
            a, m = term.state_dict()
            if a or m:
                arrays.update({f"{name}.{k}": v for k, v in a.items()})
                meta[name] = m
        return arrays, meta

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        for name, term in self.terms.items():
            pre = f"{name}."
            term.load_state_dict({k[len(pre) :]: v for k, v in arrays.items()
                                  if k.startswith(pre)}, meta.get(name) or {})  # fmt: skip

    def permute(self, order: np.ndarray) -> None:
        """Relabel every term's memory after the particles were put in `order`."""
        for term in self.terms.values():
            term.permute(order)

    def active(self) -> list[str]:
        """Names of the terms built for this scene (what runs)."""
        return list(self.terms)

    def __contains__(self, name: str) -> bool:
        return name in self.terms

    def get(self, name: str) -> Term | None:
        return self.terms.get(name)
