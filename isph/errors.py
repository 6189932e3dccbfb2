"""Exceptions raised by isph.

Every input problem is a :class:`ValueError` subclass whose message names the
offending argument, so callers can catch ``ValueError`` or the precise class.
"""

from __future__ import annotations

from collections.abc import Iterable


class InputError(ValueError):
    """An argument has the wrong shape, a non-finite value or is out of range."""


class UnknownNameError(InputError, KeyError):
    """A name (kernel, laplacian, method, ...) that no registry knows."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class NeighbourError(InputError):
    """Particles have no neighbour (or too few) inside their kernel support.

    Attributes
    ----------
    particles : tuple of int
        Every offending particle (the message names the first few).
    """

    def __init__(self, message: str, particles: Iterable[int] = ()) -> None:
        super().__init__(message)
        self.particles = tuple(int(i) for i in particles)


class SingularSystemError(InputError):
    """The linear system cannot be solved as posed (unsolvable set-up)."""


class BackendUnavailableError(InputError):
    """A linear-algebra backend was named whose libraries are not installed here."""


class SolverBreakdownError(RuntimeError):
    """A run had to stop: non-finite state or a solve that failed after its fallback."""


def particle_list(indices: Iterable[int], limit: int = 10) -> str:
    """'particle 7' or 'particles 3, 8, 12 (3 in all)', naming at most `limit`."""
    idx = [int(i) for i in indices]
    if len(idx) == 1:
        return f"particle {idx[0]}"
    shown = ", ".join(map(str, idx[:limit]))
    more = ", ..." if len(idx) > limit else ""
    return f"particles {shown}{more} ({len(idx)} in all)"
