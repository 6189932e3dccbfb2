"""``rtol = "auto"``: a solver tolerance matched to the discretisation error.

Solving the SPH Poisson system to ``rtol = 1e-8`` spends iterations reducing an
algebraic error far below the error the particles make anyway.  The rule here
stops where the algebraic error is a fraction of the estimated discretisation
error:

.. math::

    \\mathrm{rtol} = \\operatorname{clip}\\big(\\hat e_h / \\sqrt{n},\\;
    \\mathrm{RTOL\\_FLOOR},\\; \\mathrm{RTOL\\_CEILING}\\big),
    \\qquad
    \\hat e_h = \\max\\big(C_0,\\; C_p\\,(R / \\ell)^p\\big)

* :math:`\\hat e_h` estimates the relative L2 discretisation error of the
  solution from h^p scaling: :math:`R = \\kappa h` is the kernel support radius,
  :math:`\\ell` the length over which the data vary, :math:`p` the order of the
  Laplacian and :math:`C_p`, :math:`C_0` constants of the scheme
  (:data:`ERROR_MODELS`).  :math:`\\ell = \\mathrm{rms}(g) / \\mathrm{rms}(\\nabla g)`
  for g the right-hand side f and the Dirichlet data (or a previous solution,
  e.g. the last time step's pressure), capped at L / pi with L the largest
  extent of the cloud (the longest wave that fits).  For u = cos(a . x) this is
  exactly 1/|a|, since f = -|a|^2 u.
* :math:`1/\\sqrt{n}` converts an error into a residual.  The relative
  residual ``||b - A u_k|| / ||b||`` bounds the relative algebraic error only
  up to an amplification ``||A^-1|| ||b|| / ||u||``; for the SPH systems here,
  whose right-hand side carries the eliminated Dirichlet columns (entries of
  order u / h^2 next to the boundary), it was measured between 0.1 and
  0.65 sqrt(n) (n = 300 .. 17000, 2D and 3D, Dirichlet, mixed and Neumann
  boundaries, QMR + Jacobi).  Dividing by sqrt(n) keeps the algebraic error
  below the discretisation error; the two add roughly in quadrature, so the
  total error grows by at most a few per cent (the study checks it).
* Underestimating :math:`\\hat e_h` is safe (it only saves less), so the
  constants are lower envelopes of the errors the study measures: C_2 = 0.003
  for the consistent and normalised Brookshaw Laplacians (measured
  0.0030 - 0.0053 on Dirichlet boxes, 2D and 3D; 0.009 - 0.023 with Neumann
  walls), and the resolution-independent floor C_0 = 2e-3 of plain Brookshaw
  (measured 9e-3 - 1e-1: the scheme is inconsistent, its error does not fall).

Where it is accepted: ``solve_poisson(..., rtol="auto")`` (the estimate from
its points and data), ``solve(A, b, rtol="auto", error=e)`` (a matrix carries no
geometry: the caller gives the estimated error e) and the simulator's
``SolverSettings(rtol="auto")`` (the estimate from the pressure field,
:func:`step_rtol`).

A problem whose data do not vary (f constant, no Dirichlet data) has
:math:`\\ell` = L / pi; a linear solution, which the consistent scheme
reproduces exactly, is not detected and is solved as any other.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np

from ..arguments import as_field, as_mask, as_points
from ..errors import InputError
from ..kernels import DEFAULT_KERNEL, get_kernel
from ..neighbours import NeighbourList, find_neighbours
from .laplacian import DEFAULT_LAPLACIAN, LAPLACIANS

__all__ = [
    "AUTO",
    "ERROR_MODELS",
    "RTOL_CEILING",
    "RTOL_FLOOR",
    "AutoTolerance",
    "ErrorModel",
    "auto_rtol",
    "discretisation_error",
    "length_scale",
    "resolve_rtol",
    "rtol_for_error",
    "step_rtol",
]

#: the rtol value that asks for the rule
AUTO = "auto"
RTOL_FLOOR = 1e-11  # below this the residual is round-off
RTOL_CEILING = 1e-3  # above this the Krylov iterates are not yet smooth


@dataclass(frozen=True)
class ErrorModel:
    """Relative discretisation error e = max(floor, constant (R / l)^order)."""

    order: float
    constant: float
    floor: float = 0.0

    def __call__(self, r_over_l: float) -> float:
        return max(self.floor, self.constant * r_over_l**self.order)


#: error model of each Laplacian (lower envelopes of the study's measurements);
#: a Laplacian not listed uses DEFAULT_MODEL
ERROR_MODELS: dict[str, ErrorModel] = {
    "consistent": ErrorModel(2.0, 3e-3),
    "brookshaw_normalised": ErrorModel(2.0, 3e-3),
    "brookshaw": ErrorModel(2.0, 3e-3, floor=2e-3),
    "variable_density": ErrorModel(2.0, 3e-3, floor=2e-3),
}
DEFAULT_MODEL = ErrorModel(2.0, 3e-3)


@dataclass
class AutoTolerance:
    """What :func:`auto_rtol` chose and why."""

    rtol: float
    estimated_error: float
    length: float
    support_radius: float
    n: int
    laplacian: str
    seconds: float

    @property
    def resolution(self) -> float:
        """R / l: support radius over the length scale of the data."""
        return self.support_radius / self.length


def rtol_for_error(error: float, n: int) -> float:
    """The relative residual that keeps the algebraic error below `error` (n unknowns)."""
    return float(np.clip(error / math.sqrt(max(n, 1)), RTOL_FLOOR, RTOL_CEILING))


def resolve_rtol(rtol: float | str, error: float | None, n: int) -> float:
    """`rtol` itself, or for ``rtol = "auto"`` the rule's tolerance for the estimated
    relative discretisation error `error` of a system of n unknowns.

    Raises
    ------
    InputError
        For a string other than "auto", or "auto" without a positive finite `error`.
    """
    if not isinstance(rtol, str):
        return rtol
    if rtol != AUTO:
        raise InputError(f"rtol must be a number or {AUTO!r}; got {rtol!r}")
    if error is None:
        raise InputError(
            "rtol='auto' needs error=, the estimated relative discretisation error of the "
            "solution (isph.poisson.tolerance.discretisation_error); solve_poisson "
            "estimates it from the points"
        )
    if not (isinstance(error, numbers.Real) and math.isfinite(error) and error > 0):
        raise InputError(f"error must be a finite number > 0; got {error!r}")
    return rtol_for_error(float(error), n)


def discretisation_error(laplacian: str, support_radius: float, length: float) -> float:
    """Estimated relative L2 discretisation error of `laplacian` (see the module notes)."""
    model = ERROR_MODELS.get(LAPLACIANS.get(laplacian).name, DEFAULT_MODEL)
    return model(support_radius / length)


def _pairs(nl, reach: float = math.inf):
    """(i, j, r) of the pairs i != j of `nl` closer than `reach`."""
    rows = np.repeat(np.arange(nl.n), np.diff(nl.indptr))
    keep = (rows != nl.indices) & (nl.r < reach)
    return rows[keep], nl.indices[keep], nl.r[keep]


def _variation_length(g: np.ndarray, mask: np.ndarray, pairs, dim: int) -> float:
    """rms(g) / rms(grad g) over the particles in `mask` (pair differences)."""
    i, j, r = pairs
    sel = mask[i] & mask[j]
    if not sel.any() or not mask.any():
        return math.inf
    # a pair difference sees one direction: its square averages |grad g|^2 / d
    grad2 = dim * float(np.mean(((g[i[sel]] - g[j[sel]]) / r[sel]) ** 2))
    value2 = float(np.mean(g[mask] ** 2))
    return math.sqrt(value2 / grad2) if grad2 > 0 else math.inf


def length_scale(
    points: np.ndarray,
    h: float | np.ndarray,
    fields: list[tuple[np.ndarray, np.ndarray]],
    *,
    periodic=None,
    box=None,
) -> float:
    """The shortest length over which the `fields` vary, capped at L / pi.

    Parameters
    ----------
    points : (n, d)
    h : smoothing length(s); pairs closer than h are used
    fields : list of (values (n,), mask (n,) of bool)
        Each field's rms over its mask divided by the rms of its gradient,
        estimated from differences over neighbour pairs inside the mask.
    """
    x = as_points(points)
    d = x.shape[1]
    lo, hi = (np.asarray(box[0]), np.asarray(box[1])) if box is not None else (x.min(0), x.max(0))
    cap = float(np.max(hi - lo)) / math.pi
    if not fields:
        return cap
    nl = find_neighbours(x, h, support=1.0, periodic=periodic, box=box)
    pairs = _pairs(nl)
    lengths = [_variation_length(g, m, pairs, d) for g, m in fields]
    return min([cap, *lengths])


def auto_rtol(
    points: np.ndarray,
    f: np.ndarray | float | None = None,
    *,
    h: np.ndarray | float,
    dirichlet: tuple | None = None,
    laplacian: str = DEFAULT_LAPLACIAN,
    kernel: str = DEFAULT_KERNEL,
    solution: np.ndarray | None = None,
    length: float | None = None,
    periodic=None,
    box=None,
    **_solve_arguments,
) -> AutoTolerance:
    """Pick ``rtol`` for :func:`isph.poisson.solve_poisson` from the estimated
    discretisation error (the rule is in the module docstring).

    Takes the keyword arguments of ``solve_poisson`` (others, such as volume
    or neumann, are accepted and ignored), so ``auto_rtol(**kwargs)`` and
    ``solve_poisson(**kwargs, rtol=auto.rtol)`` can share them.

    Parameters
    ----------
    solution : array (n,), optional
        An approximation of u (e.g. the previous time step's pressure): its own
        length scale is used instead of that of f and the Dirichlet data.
    length : float, optional
        The length scale of the solution, if the caller knows it.

    Returns
    -------
    AutoTolerance
        ``.rtol`` and the estimate behind it.
    """
    t0 = time.perf_counter()
    x = as_points(points)
    n = x.shape[0]
    hh = as_field(h, n, "h", positive=True)
    radius = get_kernel(kernel).support * float(np.mean(hh))
    if length is None:
        everywhere = np.ones(n, dtype=bool)
        if solution is not None:
            fields = [(as_field(solution, n, "solution"), everywhere)]
        else:
            fields = []
            fixed = np.zeros(n, dtype=bool)
            if dirichlet is not None:
                fixed = as_mask(dirichlet[0], n, "dirichlet mask")
                fields.append((as_field(dirichlet[1], n, "dirichlet values"), fixed))
            if f is not None:
                fields.append((as_field(f, n, "f"), ~fixed))
        length = length_scale(x, hh, fields, periodic=periodic, box=box)
    error = discretisation_error(laplacian, radius, length)
    return AutoTolerance(
        rtol=rtol_for_error(error, n),
        estimated_error=error,
        length=float(length),
        support_radius=radius,
        n=n,
        laplacian=LAPLACIANS.get(laplacian).name,
        seconds=time.perf_counter() - t0,
    )


def step_rtol(
    nl: NeighbourList, pressure: np.ndarray, unknowns: np.ndarray, *, h: float, kernel: str,
    extent: float,
) -> float:  # fmt: skip
    """The simulator's ``rtol = "auto"``: the rule for the pressure system of a step.

    The length scale is that of the last pressure over the unknowns (pairs of the
    step's neighbour list closer than h, as :func:`length_scale` takes them),
    capped at `extent` / pi (the domain's largest extent); the error model is the
    consistent Laplacian's (the projection's K is second order on smooth fields
    as it is); n is the number of unknowns.  A pressure at rest or zero (the
    first step) has the cap as its length: the tightest tolerance.
    """
    mask = np.zeros(nl.n, dtype=bool)
    mask[unknowns] = True
    length = min(extent / math.pi, _variation_length(pressure, mask, _pairs(nl, h), nl.dim))
    error = discretisation_error("consistent", get_kernel(kernel).support * h, length)
    return rtol_for_error(error, int(unknowns.size))
