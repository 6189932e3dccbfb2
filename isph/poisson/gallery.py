"""A gallery of Poisson problems with known solutions (manufactured or closed form).

Factories are named after what they make and return a :class:`PoissonProblem`
whose :meth:`~PoissonProblem.arguments` feed :func:`isph.poisson.solve_poisson`
directly.  They serve the verification suite, the tests, the benchmark and the
accuracy-versus-time studies.

Manufactured solution: u = cos(a . x + c), a = (2.3, 1.7, 1.1)[:d], c = 0.3,
so f = Lap u = -|a|^2 u and grad u = -sin(a . x + c) a.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import exp1

from ..errors import InputError
from ..geometry import annulus, box_shell, circle, jitter, lattice, random_cloud
from ..kernels import get_kernel

__all__ = [
    "DISORDERS",
    "PoissonProblem",
    "annulus_problem",
    "box_problem",
    "gaussian_charge_problem",
    "manufactured",
    "periodic_problem",
]

WAVE = np.array([2.3, 1.7, 1.1])
PHASE = 0.3
DISORDERS = ("lattice", "jittered", "random")
JITTER = 0.5  # jitter amplitude in units of dx (uniform in +-0.25 dx)


def manufactured(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, grad u, Lap u) of the manufactured solution at points x (n, d)."""
    a = WAVE[: x.shape[1]]
    phase = x @ a + PHASE
    u = np.cos(phase)
    return u, -np.sin(phase)[:, None] * a, -(a @ a) * u


@dataclass
class PoissonProblem:
    """Points, data and exact solution of a Poisson problem Lap u = f."""

    name: str
    points: np.ndarray
    f: np.ndarray
    volume: np.ndarray | float
    h: float
    dx: float
    exact: np.ndarray
    exact_gradient: np.ndarray | None = None
    dirichlet: tuple | None = None
    neumann: tuple | None = None
    periodic: tuple[bool, ...] | None = None
    box: tuple | None = None
    floating: bool = False
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.points.shape[0]

    @property
    def dim(self) -> int:
        return self.points.shape[1]

    def arguments(self) -> dict:
        """Keyword arguments for :func:`solve_poisson` (points and f included)."""
        kw = dict(
            points=self.points,
            f=self.f,
            volume=self.volume,
            h=self.h,
            dirichlet=self.dirichlet,
            neumann=self.neumann,
        )
        if self.periodic is not None:
            kw.update(periodic=self.periodic, box=self.box)
        return kw

    def error(self, u: np.ndarray) -> float:
        """Relative L2 error of u against the exact solution.

        On floating (gauged) problems both are compared with zero mean.
        """
        e, ue = np.asarray(u, dtype=np.float64), self.exact
        if self.floating:
            e = e - e.mean()
            ue = ue - ue.mean()
        return float(np.linalg.norm(e - ue) / np.linalg.norm(ue))


def _layers(h: float, dx: float, kernel: str) -> int:
    return math.ceil(get_kernel(kernel).support * h / dx - 1e-9)


def box_problem(
    dim: int = 2,
    m: int = 32,
    *,
    disorder: str = "lattice",
    boundary: str = "dirichlet",
    support: str = "surface",
    h_factor: float = 1.3,
    kernel: str = "quartic",
    seed: int = 0,
) -> PoissonProblem:
    """Manufactured problem on the unit box [0, 1]^dim with spacing dx = 1/m.

    Parameters
    ----------
    disorder : {"lattice", "jittered", "random"}
        Interior particles on the lattice, jittered by +-dx/4, or uniformly random.
    boundary : {"dirichlet", "neumann", "mixed"}
        Conditions on the surface particles; "mixed" puts Dirichlet on the faces
        normal to the last axis and Neumann on the others.
    support : {"surface", "full"}
        "surface": one layer of boundary particles on the faces (the kernel
        support is truncated there).  "full": Dirichlet ghost layers outside the
        box as thick as the kernel support, so every interior particle has a
        full support (the setting in which brookshaw converges).
    """
    if disorder not in DISORDERS:
        raise InputError(f"disorder must be one of {DISORDERS}; got {disorder!r}")
    if boundary not in ("dirichlet", "neumann", "mixed"):
        raise InputError(f"boundary must be dirichlet, neumann or mixed; got {boundary!r}")
    dx = 1.0 / m
    h = h_factor * dx
    lo, hi = np.zeros(dim), np.ones(dim)
    if support == "full":
        if boundary != "dirichlet":
            raise InputError("support='full' needs boundary='dirichlet'")
        inner = lattice(lo, hi, dx)
        inner = _disorder(inner, disorder, dx, lo, hi, seed)
        ghost = box_shell(lo, hi, dx, _layers(h, dx, kernel))
        pts = np.concatenate([inner, ghost])
        mask = np.arange(pts.shape[0]) >= inner.shape[0]
        u, g, lap = manufactured(pts)
        return PoissonProblem(
            f"box{dim}d-{disorder}-dirichlet-full",
            pts,
            lap,
            dx**dim,
            h,
            dx,
            u,
            g,
            dirichlet=(mask, u),
        )
    if support != "surface":
        raise InputError(f"support must be 'surface' or 'full'; got {support!r}")
    # vertex lattice: boundary particles sit on the faces
    axes = [np.linspace(0.0, 1.0, m + 1)] * dim
    grid = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    on_face = (grid <= 1e-12) | (grid >= 1 - 1e-12)
    surface = on_face.any(axis=1)
    inner = _disorder(grid[~surface], disorder, dx, lo, hi, seed)
    bnd = grid[surface]
    pts = np.concatenate([inner, bnd])
    nb = np.arange(pts.shape[0]) >= inner.shape[0]
    faces = np.concatenate([np.zeros_like(on_face[~surface]), on_face[surface]])
    normals = np.where(faces, np.sign(pts - 0.5), 0.0)
    norm = np.linalg.norm(normals, axis=1)
    normals[nb] /= norm[nb, None]
    u, g, lap = manufactured(pts)
    if boundary == "dirichlet":
        dmask, nmask = nb, np.zeros_like(nb)
    elif boundary == "neumann":
        dmask, nmask = np.zeros_like(nb), nb
    else:
        dmask = faces[:, dim - 1]
        nmask = nb & ~dmask
        normals[nmask] = np.where(faces[nmask], np.sign(pts[nmask] - 0.5), 0.0)
        normals[nmask, dim - 1] = 0.0
        normals[nmask] /= np.linalg.norm(normals[nmask], axis=1)[:, None]
    gn = np.einsum("ij,ij->i", g, normals)
    return PoissonProblem(
        f"box{dim}d-{disorder}-{boundary}",
        pts,
        lap,
        dx**dim,
        h,
        dx,
        u,
        g,
        dirichlet=(dmask, u) if dmask.any() else None,
        neumann=(nmask, normals, gn) if nmask.any() else None,
        floating=not dmask.any(),
    )


def _disorder(pts: np.ndarray, disorder: str, dx: float, lo, hi, seed: int) -> np.ndarray:
    if disorder == "lattice":
        return pts
    if disorder == "jittered":
        return jitter(pts, dx, JITTER, seed)
    # random: same count, kept at least dx/4 inside the box so no particle sits on a face
    margin = 0.25 * dx
    return random_cloud(np.asarray(lo) + margin, np.asarray(hi) - margin, pts.shape[0], seed)


def annulus_problem(
    m: int = 32,
    *,
    r_in: float = 0.5,
    r_out: float = 1.0,
    disorder: str = "jittered",
    inner: str = "neumann",
    outer: str = "dirichlet",
    h_factor: float = 1.3,
    seed: int = 0,
) -> PoissonProblem:
    """Manufactured problem on an annulus (a disk when r_in = 0), dx = r_out / m.

    `inner` and `outer` are "dirichlet" or "neumann" (normals point out of the
    domain: towards the centre on the inner circle).
    """
    dx = r_out / m
    h = h_factor * dx
    c = np.zeros(2)
    body = annulus(c, r_in, r_out, dx)
    if disorder != "lattice":
        body = jitter(body, dx, JITTER, seed)
    parts, normals, kinds = [body], [np.zeros_like(body)], [np.zeros(body.shape[0], int)]
    circles = [(r_out, False, outer)] + ([(r_in, True, inner)] if r_in > 0 else [])
    for radius, inward, kind in circles:
        p, nrm = circle(c, radius, dx, inward=inward)
        parts.append(p)
        normals.append(nrm)
        kinds.append(np.full(p.shape[0], 1 if kind == "dirichlet" else 2))
    pts, nrm, kind = np.concatenate(parts), np.concatenate(normals), np.concatenate(kinds)
    u, g, lap = manufactured(pts)
    dmask, nmask = kind == 1, kind == 2
    return PoissonProblem(
        f"annulus-{disorder}-{inner}-{outer}",
        pts,
        lap,
        dx * dx,
        h,
        dx,
        u,
        g,
        dirichlet=(dmask, u) if dmask.any() else None,
        neumann=(nmask, nrm, np.einsum("ij,ij->i", g, nrm)) if nmask.any() else None,
        floating=not dmask.any(),
    )


def gaussian_charge_problem(
    m: int = 32,
    *,
    radius: float = 1.0,
    sigma: float = 0.15,
    charge: float = 1.0,
    permittivity: float = 1.0,
    disorder: str = "jittered",
    h_factor: float = 1.3,
    seed: int = 0,
) -> PoissonProblem:
    """Electrostatics: a Gaussian charge in a grounded disk (2D).

    Lap phi = -rho / eps, rho = Q / (2 pi s^2) exp(-r^2 / (2 s^2)), phi(R) = 0.
    Closed form (Gauss's law, q(r) = Q (1 - exp(-r^2/2s^2))):

        E(r) = q(r) / (2 pi eps r),
        phi(r) = Q / (2 pi eps) [ln(R/r) + (E1(R^2/2s^2) - E1(r^2/2s^2)) / 2],

    with E1 the exponential integral; E = -grad phi = E(r) x / r.
    """
    dx = radius / m
    body = annulus(np.zeros(2), 0.0, radius, dx)
    if disorder != "lattice":
        body = jitter(body, dx, JITTER, seed)
    rim, _ = circle(np.zeros(2), radius, dx)
    pts = np.concatenate([body, rim])
    r = np.linalg.norm(pts, axis=1)
    s2 = 2 * sigma**2
    k = charge / (2 * np.pi * permittivity)
    rho = charge / (np.pi * s2) * np.exp(-(r**2) / s2)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = k * (np.log(radius / r) + 0.5 * (exp1(radius**2 / s2) - exp1(r**2 / s2)))
        er = k * -np.expm1(-(r**2) / s2) / r
    # r -> 0 limit: ln R + (gamma + E1(R^2/s2) - ln s2) / 2
    at0 = r < 1e-12
    phi[at0] = k * (np.log(radius) + 0.5 * (np.euler_gamma + exp1(radius**2 / s2) - np.log(s2)))
    er[at0] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        field_ = np.where(at0[:, None], 0.0, er[:, None] * pts / r[:, None])
    mask = np.arange(pts.shape[0]) >= body.shape[0]
    return PoissonProblem(
        f"gaussian-charge-disk-{disorder}",
        pts,
        -rho / permittivity,
        dx * dx,
        h_factor * dx,
        dx,
        phi,
        -field_,  # grad phi = -E
        dirichlet=(mask, 0.0),
        info={"electric_field": field_},
    )


def periodic_problem(m: int = 32, *, disorder: str = "jittered", seed: int = 0) -> PoissonProblem:
    """The doubly periodic unit square, u = sin(2 pi x) cos(2 pi y), dx = 1/m.

    Floating (no anchoring row) and compatible in the continuum (u and f have
    zero mean), so the compatibility defect is discretisation error only.
    """
    dx = 1.0 / m
    x = lattice([0, 0], [1, 1], dx)
    if disorder == "jittered":
        x = jitter(x, dx, JITTER, seed) % 1.0
    elif disorder != "lattice":
        raise InputError(f"disorder must be 'lattice' or 'jittered'; got {disorder!r}")
    u = np.sin(2 * np.pi * x[:, 0]) * np.cos(2 * np.pi * x[:, 1])
    return PoissonProblem(
        f"periodic-{disorder}", x, -8 * np.pi**2 * u, dx * dx, 1.3 * dx, dx, u,
        periodic=(True, True), box=([0.0, 0.0], [1.0, 1.0]), floating=True,
    )  # fmt: skip
