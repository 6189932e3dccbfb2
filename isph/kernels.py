"""Smoothing kernels: W(R) and dW/dR with their 1D/2D/3D normalisation.

Every kernel here is piecewise polynomial in R = r/h, so each is stored as
data: a list of pieces ``(b_k, P_k)`` with

    W(r, h) = sigma_d / h^d * sum_{k : R < b_k} P_k(R),

``P_k`` given by its coefficients in ascending powers.  One numba routine
(:func:`kernel_value`) evaluates any kernel, so the neighbour, operator and
matrix loops are compiled once and cached, whatever kernel a run selects.

Registered kernels (``KERNELS``):

``quartic`` (default)
    Liu & Liu (2003), *Smoothed Particle Hydrodynamics: a meshfree particle
    method*, eq. (3.13): W = sigma (2/3 - 9/8 R^2 + 19/24 R^3 - 5/32 R^4),
    0 <= R < 2; sigma = 1/h, 15/(7 pi h^2), 315/(208 pi h^3).
``cubic_spline``
    Monaghan & Lattanzio (1985): sigma [(2-R)^3/4 - (1-R)_+^3], R < 2;
    sigma = 2/(3h), 10/(7 pi h^2), 1/(pi h^3).
``wendland_c2``
    Wendland (1995), in the support-2h scaling of Dehnen & Aly (2012):
    2D/3D sigma (1-R/2)^4 (2R+1), sigma = 7/(4 pi h^2), 21/(16 pi h^3);
    1D sigma (1-R/2)^3 (1.5R+1), sigma = 5/(8h).
``quintic_spline``
    Morris, Fox & Zhu (1997): sigma [(3-R)^5 - 6(2-R)_+^5 + 15(1-R)_+^5], R < 3;
    sigma = 1/(120 h), 7/(478 pi h^2), 1/(120 pi h^3).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.polynomial import polynomial as npoly

from .errors import InputError
from .registry import Registry

__all__ = [
    "DEFAULT_KERNEL",
    "KERNELS",
    "Kernel",
    "get_kernel",
    "kernel_value",
    "lattice_concentration",
    "lattice_offsets",
]

DEFAULT_KERNEL = "quartic"


def _power(b: float, p: int, c: float) -> np.ndarray:
    """Ascending coefficients of c * (b - R)^p."""
    return c * npoly.polypow([b, -1.0], p)


@dataclass(frozen=True)
class Kernel:
    """A piecewise-polynomial smoothing kernel of compact support ``support * h``.

    Parameters
    ----------
    name : str
        Registry name.
    support : float
        kappa: W vanishes for r >= kappa h.
    sigma : dict
        Normalisation constant per dimension (for h = 1).
    pieces : dict
        Per dimension, a tuple of ``(bound, coefficients)``; dimensions not
        listed use the entry for key 0.
    """

    name: str
    support: float
    sigma: dict[int, float]
    pieces: dict[int, tuple[tuple[float, np.ndarray], ...]] = field(repr=False)

    def table(self, dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Packed arrays for the numba evaluators: (bounds, W coeffs, dW/dR coeffs).

        Coefficients already include sigma_d (for h = 1).
        """
        self._check_dim(dim)
        pieces = self.pieces.get(dim, self.pieces[0])
        degree = max(len(c) for _, c in pieces)
        bounds = np.array([b for b, _ in pieces], dtype=np.float64)
        w = np.zeros((len(pieces), degree))
        dw = np.zeros((len(pieces), degree))
        for k, (_, c) in enumerate(pieces):
            w[k, : len(c)] = self.sigma[dim] * c
            dc = npoly.polyder(c)
            dw[k, : len(dc)] = self.sigma[dim] * dc
        return bounds, w, dw

    def _check_dim(self, dim: int) -> None:
        if dim not in self.sigma:
            raise InputError(f"dim must be 1, 2 or 3; got {dim!r}")

    def W(self, r: np.ndarray, h: float | np.ndarray, dim: int) -> np.ndarray:
        """Kernel value W(r, h) in `dim` dimensions (vectorised)."""
        bounds, w, _ = self.table(dim)
        h = np.asarray(h, dtype=np.float64)
        return _horner_pieces(np.asarray(r) / h, bounds, w) / h**dim

    def dWdR(self, r: np.ndarray, h: float | np.ndarray, dim: int) -> np.ndarray:
        """dW/dR with R = r/h (so grad W = dWdR / h * x_ij / r)."""
        bounds, _, dw = self.table(dim)
        h = np.asarray(h, dtype=np.float64)
        return _horner_pieces(np.asarray(r) / h, bounds, dw) / h**dim

    def cutoff(self, h: float | np.ndarray) -> float | np.ndarray:
        """Support radius kappa * h."""
        return self.support * h


def _horner_pieces(q: np.ndarray, bounds: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    out = np.zeros_like(q)
    for b, c in zip(bounds, coeffs, strict=True):
        out += np.where(q < b, npoly.polyval(q, c), 0.0)
    return out


@njit(cache=True, inline="always")
def kernel_value(q: float, bounds: np.ndarray, coeffs: np.ndarray) -> float:
    """Evaluate a packed kernel table at R = q (W or dW/dR, whichever table is given)."""
    s = 0.0
    for k in range(bounds.shape[0]):
        if q < bounds[k]:
            p = 0.0
            for m in range(coeffs.shape[1] - 1, -1, -1):
                p = p * q + coeffs[k, m]
            s += p
    return s


KERNELS: Registry[Kernel] = Registry("kernel")

KERNELS.add(
    "quartic",
    Kernel(
        "quartic",
        2.0,
        {1: 1.0, 2: 15.0 / (7.0 * math.pi), 3: 315.0 / (208.0 * math.pi)},
        {0: ((2.0, np.array([2.0 / 3.0, 0.0, -9.0 / 8.0, 19.0 / 24.0, -5.0 / 32.0])),)},
    ),
)
KERNELS.add(
    "cubic_spline",
    Kernel(
        "cubic_spline",
        2.0,
        {1: 2.0 / 3.0, 2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi},
        {0: ((2.0, _power(2.0, 3, 0.25)), (1.0, _power(1.0, 3, -1.0)))},
    ),
)
KERNELS.add(
    "wendland_c2",
    Kernel(
        "wendland_c2",
        2.0,
        {1: 5.0 / 8.0, 2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)},
        {
            0: ((2.0, npoly.polymul(npoly.polypow([1.0, -0.5], 4), [1.0, 2.0])),),
            1: ((2.0, npoly.polymul(npoly.polypow([1.0, -0.5], 3), [1.0, 1.5])),),
        },
    ),
)
KERNELS.add(
    "quintic_spline",
    Kernel(
        "quintic_spline",
        3.0,
        {1: 1.0 / 120.0, 2: 7.0 / (478.0 * math.pi), 3: 1.0 / (120.0 * math.pi)},
        {0: ((3.0, _power(3.0, 5, 1.0)), (2.0, _power(2.0, 5, -6.0)), (1.0, _power(1.0, 5, 15.0)))},
    ),
)


def get_kernel(kernel: str | Kernel) -> Kernel:
    """Look up a kernel by name (a :class:`Kernel` passes through)."""
    return kernel if isinstance(kernel, Kernel) else KERNELS.get(kernel)


def lattice_offsets(kernel: str | Kernel, dim: int, h_over_dx: float) -> np.ndarray:
    """The neighbours of a lattice point inside the kernel's support: offsets (m, dim)
    in units of dx, the point itself left out (h = `h_over_dx` dx)."""
    reach = get_kernel(kernel).support * float(h_over_dx)
    n = int(np.ceil(reach)) + 1
    pts = np.array([p for p in itertools.product(range(-n, n + 1), repeat=dim) if any(p)], float)
    return pts[np.linalg.norm(pts, axis=1) < reach]


@functools.lru_cache(maxsize=32)
def lattice_concentration(kernel: str, dim: int, h_over_dx: float) -> float:
    """C = sum_j V_j W_ij on an unbounded lattice (V = dx^d): the concentration of
    evenly spread particles, 1 up to the kernel's lattice error."""
    k = get_kernel(kernel)
    h = float(h_over_dx)  # dx = 1
    r = np.linalg.norm(lattice_offsets(k, dim, h), axis=1)
    return float(k.W(np.zeros(1), h, dim)[0] + k.W(r, h, dim).sum())
