"""Exceptions raised by isph.

Every input problem is a :class:`ValueError` subclass whose message names the
offending argument, so callers can catch ``ValueError`` or the precise class.
"""

from __future__ import annotations


class InputError(ValueError):
    """An argument has the wrong shape, a non-finite value or is out of range."""


class UnknownNameError(InputError, KeyError):
    """A name (kernel, laplacian, method, ...) that no registry knows."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0])


class NeighbourError(InputError):
    """A particle has no neighbour (or too few) inside its kernel support."""


class SingularSystemError(InputError):
    """The linear system cannot be solved as posed (unsolvable set-up)."""


class BackendUnavailableError(InputError):
    """A linear-algebra backend was named whose libraries are not installed here."""


class SolverBreakdownError(RuntimeError):
    """A run had to stop: non-finite state or a solve that failed after its fallback."""
