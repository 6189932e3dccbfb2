"""Time schemes of the explicit accelerations, each owning its history.

The projection step advances the explicit terms (gravity, viscosity, ...) by
u* = u^n + dt a*, where the scheme gives a* from this step's accelerations and
what it remembers of earlier ones.  ``SCHEMES`` maps ``scene.time.scheme`` to a
class; a scheme's memory travels with the run's step state (sliced to a step's
active particles, permuted on a re-sort, saved in checkpoints) through the
methods below, so no other module knows its layout.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..registry import Registry

__all__ = ["SCHEMES", "AdamsBashforth", "ForwardEuler", "TimeScheme"]


class TimeScheme:
    """The interface, and forward Euler: a* = a^n, no memory."""

    NAME = "euler"

    def extrapolate(self, accel: np.ndarray, fluid: np.ndarray, dt: float) -> np.ndarray:
        """a* from this step's accelerations `accel` (n, d); remembers what it needs."""
        return accel

    def restricted(self, idx: np.ndarray) -> TimeScheme:
        """The scheme's memory of the particles `idx` (a step's active part, or a
        re-sort's order)."""
        return self

    def absorb(self, part: TimeScheme, idx: np.ndarray, n: int) -> None:
        """Take over what a restricted step's scheme `part` remembers (the particles
        `idx` of `n`; none remembered for the others)."""

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """(arrays, JSON-able meta) of the memory."""
        return {}, {}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Restore the memory from :meth:`state_dict`'s entries (others ignored)."""


class AdamsBashforth(TimeScheme):
    """Second-order Adams-Bashforth extrapolation of the fluid accelerations.

    a* = a^n + (dt / (2 dt_old)) (a^n - a^{n-1}) (variable-step AB2; Hairer, Norsett
    & Wanner 1993, Solving ODEs I, §III.5).  Forward Euler on the explicit convective
    and viscous terms carries a numerical viscosity -|u|^2 dt / 2; AB2 removes it to
    third order.  The first step, and the first after the particle set changed
    size, is Euler.

    Attributes
    ----------
    acceleration : ndarray (n, d) or None
        The last step's accelerations a^{n-1}.
    dt : float or None
        Its time step.
    """

    NAME = "ab2"

    def __init__(self, acceleration: np.ndarray | None = None, dt: float | None = None) -> None:
        self.acceleration, self.dt = acceleration, dt

    def extrapolate(self, accel: np.ndarray, fluid: np.ndarray, dt: float) -> np.ndarray:
        old, dt_old = self.acceleration, self.dt
        self.acceleration, self.dt = accel.copy(), dt
        if old is None or old.shape != accel.shape:
            return accel
        out = accel.copy()
        out[fluid] += dt / (2.0 * dt_old) * (accel[fluid] - old[fluid])
        return out

    def restricted(self, idx: np.ndarray) -> AdamsBashforth:
        return AdamsBashforth(None if self.acceleration is None else self.acceleration[idx],
                              self.dt)  # fmt: skip

    def absorb(self, part: TimeScheme, idx: np.ndarray, n: int) -> None:
        a = getattr(part, "acceleration", None)
        self.dt = getattr(part, "dt", None)
        if a is None:
            self.acceleration = None
            return
        self.acceleration = np.zeros((n, *a.shape[1:]))
        self.acceleration[idx] = a

    def state_dict(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        # the keys of the checkpoints written before the scheme owned its history
        arrays = {} if self.acceleration is None else {"acceleration": self.acceleration.copy()}
        return arrays, {"acceleration_dt": self.dt}

    def load_state_dict(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        a = arrays.get("acceleration")
        self.acceleration = None if a is None else np.array(a)
        self.dt = meta.get("acceleration_dt")


ForwardEuler = TimeScheme

SCHEMES: Registry[type[TimeScheme]] = Registry("time scheme", "scene.time.scheme")
SCHEMES.add(ForwardEuler.NAME, ForwardEuler)
SCHEMES.add(AdamsBashforth.NAME, AdamsBashforth)
