"""The fluid's mechanical energy books: what each stage of a step did to it.

The fluid's energy is E = K + P, K = sum_f m_f |v_f|^2 / 2 and P = -sum_f m_f g . x_f
(g the uniform body force, zero without one).  A step changes v in three stages and x
in one, and each change is booked by name (J, per step):

* ``work.<term>``: the work of a named non-pressure term, dt sum_f m_f u_mid . a_term
  with the step's mean velocity u_mid = (u^n + u^{n+1}) / 2; the body force's is K
  gained from P, a viscosity's its dissipation (<= 0 when it dissipates) plus,
  beside a moving wall, the wall's shear work (a driven cavity books it > 0);
* ``work.scheme``: what the time scheme adds to the terms' works (Adams-Bashforth's
  history; round-off for forward Euler);
* ``pressure``: sum_f m_f u_mid . (u^{n+1} - u*), the projection's work (its carried
  pressure included); with the terms' works exactly K(u^{n+1}) - K(u^n), since
  u^{n+1} - u^n = dt a + (u^{n+1} - u*).  With the mean velocity a fluid at rest
  books nothing (the predictor's g dt, removed by the projection, is no work), and an
  incompressible fluid with p = 0 on a free surface and walls at rest should book
  none: the first entry to read when a free-surface flow gains energy;
* ``carry``: the change of K by the shift's velocity carry;
* ``potential.moves``: the change of P by the move dt v^{n+1} (its sum with the body
  force's work is the energy the time integration of gravity creates: K is gained
  with the predictor's mean velocity, P lost with the new one);
* ``potential.shift``: the change of P by the shift (and a density relaxation's move);
* ``constraints``: the change of K + P by the wall clamp (a particle put back inside
  the wall gap loses its velocity into the wall) and the periodic wrap.

The entries add up to the step's change of E; ``residual`` is what they leave (round-
off when the books are complete: tested).  :func:`balance` sums a run's books.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

__all__ = [
    "STATE",
    "EnergyBalance",
    "balance",
    "cumulative",
    "entries",
    "kinetic",
    "mechanical",
    "potential",
    "power",
]

#: the keys of a step's books that are not entries: E at its start and end, and what
#: the entries leave of the change
STATE = ("start", "end", "residual")


def entries(book: Mapping[str, float]) -> dict[str, float]:
    """The entries of one step's books (all but :data:`STATE`)."""
    return {k: v for k, v in book.items() if k not in STATE}


def kinetic(m: np.ndarray, v: np.ndarray) -> float:
    """sum_i m_i |v_i|^2 / 2."""
    return float(0.5 * np.einsum("i,ia,ia->", m, v, v))


def potential(m: np.ndarray, x: np.ndarray, g: np.ndarray) -> float:
    """-sum_i m_i g . x_i (zero without a body force)."""
    return float(-np.einsum("i,ia,a->", m, x, g)) if np.any(g) else 0.0


def mechanical(m: np.ndarray, x: np.ndarray, v: np.ndarray, g: np.ndarray) -> float:
    """E = K + P of particles of masses m at x moving at v under the body force g."""
    return kinetic(m, v) + potential(m, x, g)


def power(m: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    """sum_i m_i v_i . a_i."""
    return float(np.einsum("i,ia,ia->", m, v, a))


@dataclass
class EnergyBalance:
    """A run's energy books summed over its steps (J).

    ``start`` and ``end`` are E = K + P at the first step's start and the last
    step's end; ``entries`` the books' sums by name; ``gravity_integration`` the
    energy the time integration of the body force created (its work plus the P
    change of the moves); ``residual`` what the entries leave of end - start.
    """

    start: float
    end: float
    entries: dict[str, float]
    gravity_integration: float
    residual: float

    @property
    def change(self) -> float:
        return self.end - self.start

    def as_dict(self) -> dict:
        return {
            "start": self.start,
            "end": self.end,
            "change": self.change,
            "relative_change": self.change / abs(self.start) if self.start else float("nan"),
            "entries": dict(self.entries),
            "gravity_integration": self.gravity_integration,
            "residual": self.residual,
        }


def balance(
    books: Iterable[Mapping[str, float]], body_force_terms: Iterable[str] = ()
) -> EnergyBalance | None:
    """The books of a run's steps (each with "start", "end" and the entries) summed;
    None for no steps.  `body_force_terms` name the terms whose work is the body
    force's (for ``gravity_integration``)."""
    books = list(books)
    if not books:
        return None
    total: dict[str, float] = {}
    for b in books:
        for k, v in entries(b).items():
            total[k] = total.get(k, 0.0) + v
    start, end = books[0]["start"], books[-1]["end"]
    grav = sum(total.get(f"work.{t}", 0.0) for t in body_force_terms)
    grav += total.get("potential.moves", 0.0) if grav else 0.0
    return EnergyBalance(start, end, total, grav, end - start - sum(total.values()))


def cumulative(
    t0: float, times: Iterable[float], books: Iterable[Mapping[str, float]]
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(t, name -> running sum) of a run's books: t is `t0` (the first step's start)
    and the steps' end `times`, every sum 0 at t0; ``"E - E0"`` is the energy's
    change, which the entries add up to (less the residual)."""
    books = list(books)
    t = np.concatenate([[t0], np.asarray(list(times), dtype=float)])
    names = sorted({k for b in books for k in entries(b)})
    sums = {k: np.concatenate([[0.0], np.cumsum([b.get(k, 0.0) for b in books])]) for k in names}
    if books:
        sums["E - E0"] = np.array([0.0] + [b["end"] - books[0]["start"] for b in books])
    return t, sums
