"""Term base class, parameter declarations and the per-scene Physics container."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from ..errors import InputError
from ..registry import Registry

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["HOOKS", "PHYSICS", "Param", "Physics", "Term"]

#: every hook a term may implement, in the order a step calls them
HOOKS = (
    "periodic_axes",  # -> which axes wrap (neighbour search, advection)
    "wall_velocity",  # (ctx) -> wall velocities and accelerations at t + dt
    "surface",  # (ctx) -> free-surface rows of the pressure equation
    "body_force",  # () -> a uniform body force (gravity), for the wall pressures
    "acceleration",  # (ctx) -> non-pressure accelerations of every particle (predictor)
    "dt_limit",  # (scene, particles) -> the largest stable time step of the term
    "shift",  # (ctx) -> particle shifts after the projection
    "fixed_frame",  # (attribute) the particles do not move (Eulerian frame)
)


@dataclass(frozen=True)
class Param:
    """A term parameter: default (None: required), validity check and its meaning."""

    default: Any
    check: Callable[[Any, Scene], bool]
    meaning: str


class Term:
    """Base class of a physics term.

    Subclasses set ``NAME``, ``PARAMS`` (name -> :class:`Param`), ``HOOKS``
    (the subset of :data:`HOOKS` they implement) and a docstring with the
    formula and its reference.
    """

    NAME: ClassVar[str] = ""
    PARAMS: ClassVar[dict[str, Param]] = {}
    HOOKS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, scene: Scene, **params: Any) -> None:
        self.scene = scene
        self.params = self.check(params, scene)

    @classmethod
    def check(cls, params: dict[str, Any] | None, scene: Scene) -> dict[str, Any]:
        """Fill defaults and validate; errors name the effect and the parameter."""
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
    bad = set(cls.HOOKS) - set(HOOKS)
    if bad:
        raise ValueError(f"{cls.__name__} declares unknown hooks {sorted(bad)}")
    for name in (cls.NAME, *aliases):
        PHYSICS.add(name, cls)
    return cls


class Physics:
    """The terms a scene names, and one list of them per hook."""

    def __init__(self, scene: Scene) -> None:
        self.terms: dict[str, Term] = {
            name: PHYSICS.get(name)(scene, **(params or {}))
            for name, params in scene.effects.items()
        }
        self.hooks: dict[str, list[Term]] = {
            hook: [t for t in self.terms.values() if hook in t.HOOKS] for hook in HOOKS
        }

    def periodic_axes(self, dim: int):
        """Mask of the axes some term makes periodic (all False without one)."""
        import numpy as np

        mask = np.zeros(dim, dtype=bool)
        for term in self.hooks["periodic_axes"]:
            mask |= term.periodic_axes()
        return mask

    def active(self) -> list[str]:
        """Names of the terms built for this scene (what runs)."""
        return list(self.terms)

    def __contains__(self, name: str) -> bool:
        return name in self.terms

    def get(self, name: str) -> Term | None:
        return self.terms.get(name)
