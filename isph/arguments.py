"""Argument checks shared by the public entry points.

Each check names the argument it inspects, so an error says exactly which input
is wrong (shape, dtype, NaN/inf, range).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError


def as_points(
    points: object, name: str = "points", dims: tuple[int, ...] = (1, 2, 3)
) -> np.ndarray:
    """Return `points` as a C-contiguous float64 array of shape (n, d), d in `dims`."""
    a = np.asarray(points, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] not in dims or a.shape[0] == 0:
        raise InputError(
            f"{name} must have shape (n, d) with n >= 1 and d in {dims}; got {np.shape(points)}"
        )
    require_finite(a, name)
    return np.ascontiguousarray(a)


def require_finite(a: np.ndarray, name: str) -> None:
    """Raise if `a` holds NaN or inf, giving the first offending index."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise InputError(
            f"{name} contains a non-finite value (NaN or inf) at index {tuple(int(i) for i in idx)}"
        )


def as_field(values: object, n: int, name: str, *, positive: bool = False) -> np.ndarray:
    """Return a per-particle float64 array of shape (n,); a scalar is broadcast."""
    a = np.asarray(values, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise InputError(f"{name} must be a scalar or have shape ({n},); got shape {a.shape}")
    require_finite(a, name)
    if positive and (a <= 0).any():
        i = int(np.argmax(a <= 0))
        raise InputError(f"{name} must be > 0 everywhere; {name}[{i}] = {a[i]!r}")
    return np.ascontiguousarray(a)


def as_mask(mask: object, n: int, name: str) -> np.ndarray:
    """Return a boolean mask of shape (n,) (index arrays are accepted too)."""
    a = np.asarray(mask)
    if a.dtype == bool:
        if a.shape != (n,):
            raise InputError(f"{name} must be a boolean array of shape ({n},); got shape {a.shape}")
        return a.copy()
    if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
        if a.size and (a.min() < -n or a.max() >= n):
            raise InputError(f"{name} holds indices outside 0..{n - 1}")
        m = np.zeros(n, dtype=bool)
        m[a] = True
        return m
    raise InputError(
        f"{name} must be a boolean mask of shape ({n},) or an integer index array; "
        f"got {a.dtype} {a.shape}"
    )


def as_vectors(values: object, n: int, d: int, name: str) -> np.ndarray:
    """Return an (n, d) float64 array (one vector per particle)."""
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (n, d):
        raise InputError(f"{name} must have shape ({n}, {d}); got {a.shape}")
    require_finite(a, name)
    return np.ascontiguousarray(a)


def as_indices(mask: object, n: int, name: str) -> np.ndarray:
    """Particle indices from a boolean mask (ascending) or an index array (its order kept).

    Values given one per masked particle follow this order.
    """
    a = np.asarray(mask)
    if a.dtype == bool:
        return np.flatnonzero(as_mask(a, n, name))
    as_mask(a, n, name)  # checks type and range
    out = np.asarray(a, dtype=np.int64) % n
    if np.unique(out).size != out.size:
        raise InputError(f"{name} lists a particle more than once")
    return out
