"""One small registry helper shared by every plug-in family.

A registry maps a name to an implementation (a class, a function or a data
object).  Families: kernels, laplacians, solvers, preconditioners, physics
terms.  Looking up an unknown name raises :class:`~isph.errors.UnknownNameError`
listing the valid names, so a typo in a scene or on the command line is a clear
error, not a ``KeyError``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Generic, TypeVar

from .errors import UnknownNameError

T = TypeVar("T")


class Registry(Generic[T]):
    """Name -> implementation mapping with helpful errors.

    Parameters
    ----------
    kind : str
        What the registry holds ("kernel", "solver", ...), used in messages.
    argument : str, optional
        The argument name users pass these names through (e.g. ``"method"``),
        used in messages; defaults to `kind`.
    """

    def __init__(self, kind: str, argument: str | None = None) -> None:
        self.kind = kind
        self.argument = argument or kind
        self._items: dict[str, T] = {}
        self._aliases: dict[str, str] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: ``@REGISTRY.register("name")`` adds the decorated object."""

        def add(obj: T) -> T:
            self.add(name, obj)
            return obj

        return add

    def add(self, name: str, obj: T) -> None:
        """Add `obj` under `name`; names are unique."""
        if name in self._items:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self._items[name] = obj

    def alias(self, name: str, target: str) -> None:
        """Accept `name` for the registered `target` (an older name kept for files and
        calls that still use it; not listed by :meth:`names`)."""
        if name in self._items or name in self._aliases:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self.get(target)
        self._aliases[name] = target

    def get(self, name: str) -> T:
        """Return the implementation registered as `name`.

        Raises
        ------
        UnknownNameError
            If `name` is not registered; the message lists the valid names.
        """
        if isinstance(name, str) and name in self._aliases:
            name = self._aliases[name]
        if not isinstance(name, str) or name not in self._items:
            raise UnknownNameError(
                f"unknown {self.argument} {name!r}; valid {self.kind} names are: "
                + ", ".join(self._items)
            )
        return self._items[name]

    __getitem__ = get

    def names(self) -> tuple[str, ...]:
        """The registered names, in registration order."""
        return tuple(self._items)

    keys = names

    def __contains__(self, name: object) -> bool:
        return name in self._items or name in self._aliases

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self._items)})"
