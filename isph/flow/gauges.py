"""Wave gauges: the free-surface elevation of a particle fluid along vertical lines.

A gauge at horizontal position x_g reads the height where the fluid's kernel
concentration

    C(q) = sum_j V_j W(|q - x_j|, h)

falls through half its value in the bulk (``level`` times the lattice's
concentration, :func:`~isph.kernels.lattice_concentration`),
the highest such crossing on the line.  This is how SPH codes measure a surface
elevation (DualSPHysics' ``MeasureTool`` wave gauges read the height where the
kernel-interpolated mass falls below half the reference, Crespo et al. 2015,
Comput. Phys. Commun. 187:204): C is a smooth function of the positions, so the
reading moves continuously as particles move, while the highest particle near
a line jumps by a spacing whenever a surface particle drifts across (the
standing wave's column-top amplitude jumped by 0.4-0.7 a at nx 20 from one
step to the next).  On a lattice the crossing sits about half a spacing above
the top particles' centres, where the fluid's surface is.
"""

from __future__ import annotations

import numpy as np

from ..arguments import as_points
from ..errors import InputError
from ..kernels import get_kernel, lattice_concentration
from ..neighbours import find_neighbours

__all__ = ["surface_elevation"]


def surface_elevation(
    x: np.ndarray,
    volume: float | np.ndarray,
    gauges: np.ndarray,
    h: float,
    dx: float,
    kernel: str = "quartic",
    *,
    level: float = 0.5,
    samples_per_dx: int = 8,
) -> np.ndarray:
    """The free-surface elevation at each gauge (the last axis is the vertical).

    Parameters
    ----------
    x : (n, d) fluid particle positions
    volume : float or (n,) particle volumes V_j
    gauges : (m,) (2D) or (m, 2) (3D) horizontal positions of the gauges
    h, dx : smoothing length and particle spacing
    kernel : kernel name
    level : the fraction of the lattice concentration that marks the surface
    samples_per_dx : samples along each line per spacing (the crossing is
        interpolated linearly between two)

    Returns
    -------
    ndarray (m,)
        The height of the highest crossing of C = level * C_lattice on each line;
        NaN where the line meets no fluid.
    """
    pts = as_points(x, "x", dims=(2, 3))
    d = pts.shape[1]
    g = np.asarray(gauges, dtype=np.float64).reshape(-1, d - 1)
    if not np.isfinite(g).all():
        raise InputError("gauges must be finite")
    if not 0.0 < level < 1.0:
        raise InputError(f"level must be in (0, 1); got {level}")
    k = get_kernel(kernel)
    reach = k.support * h
    v = np.broadcast_to(np.asarray(volume, dtype=np.float64), (pts.shape[0],))
    step = dx / samples_per_dx
    c_ref = level * lattice_concentration(k.name, d, h / dx)
    # each line sampled from one support above its highest particle within a support
    # down to two below it (where the crossing is unless the top is spray); a line
    # without a wet sample there is sampled over the whole depth
    near = np.linalg.norm(pts[None, :, :-1] - g[:, None, :], axis=2) < reach
    top = np.where(near, pts[None, :, -1], -np.inf).max(axis=1)
    out = np.full(g.shape[0], np.nan)
    lines = np.flatnonzero(np.isfinite(top))
    window = np.arange(-2.0 * reach, reach + step, step)
    for full in (False, True):
        if lines.size == 0:
            break
        offsets = (np.arange(pts[:, -1].min() - reach, pts[:, -1].max() + reach + step, step)
                   if full else window)  # fmt: skip
        heights = offsets[None, :] if full else top[lines, None] + offsets[None, :]
        heights = np.broadcast_to(heights, (lines.size, offsets.size))
        c = _concentration(pts, v, g[lines], heights, h, k) / c_ref
        wet = c >= 1.0
        found = wet.any(axis=1)
        for i in np.flatnonzero(found):  # the gauges are few; heights ascend
            ci, hi = c[i], heights[i]
            j = np.flatnonzero(ci >= 1.0)[-1]  # wet below, dry above (the range ends dry)
            out[lines[i]] = hi[j] + (hi[j + 1] - hi[j]) * (ci[j] - 1.0) / (ci[j] - ci[j + 1])
        lines = lines[~found]
    return out


def _concentration(pts, v, gauges, heights, h, k) -> np.ndarray:
    """C = sum_j V_j W(|q - x_j|, h) at the samples q = (gauge, height), (m, s)."""
    m, s = heights.shape
    d = pts.shape[1]
    q = np.concatenate([np.repeat(gauges, s, axis=0), heights.reshape(-1, 1)], axis=1)
    nq = q.shape[0]
    apart = np.arange(nq + pts.shape[0]) < nq  # no sample-sample pairs
    nl = find_neighbours(np.concatenate([q, pts]), h, support=k.support, apart=apart)
    rows = nl.rows()
    take = (rows < nq) & (nl.indices >= nq)
    j = nl.indices[take] - nq
    c = np.bincount(rows[take], v[j] * k.W(nl.r[take], h, d), minlength=nq)
    return c.reshape(m, s)
