"""`solve_poisson`: particles + f + boundary conditions -> PoissonResult.

Pipeline: check the arguments -> neighbour search -> Laplacian and boundary rows straight
into CSR -> gauge of floating components (:class:`~isph.poisson.system.PoissonSystem`)
-> preconditioned Krylov solve -> zero-mean gauge.  Every stage is timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..arguments import as_field, as_points
from ..errors import InputError, NeighbourError, particle_list
from ..kernels import DEFAULT_KERNEL, get_kernel
from ..neighbours import NeighbourList, find_neighbours
from .backends import BACKENDS, DEFAULT_BACKEND, Backend, get_backend
from .boundary import BoundaryConditions, parse_boundary
from .defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER, DEFAULT_RTOL
from .fallback import FallbackChain
from .laplacian import DEFAULT_LAPLACIAN, LAPLACIANS
from .options import SolverOptions
from .preconditioners import PRECONDITIONERS
from .result import PoissonResult
from .solvers import SOLVERS, solve_scipy
from .system import PoissonSystem, check_rows, with_dirichlet_values
from .tolerance import AUTO, auto_rtol, resolve_rtol

__all__ = [
    "PoissonResult",
    "PoissonSetup",
    "check_rows",
    "lonely_error",
    "lonely_particles",
    "poisson_system",
    "solve_on_neighbours",
    "solve_poisson",
    "with_dirichlet_values",
]


@dataclass
class PoissonSetup:
    """The checked inputs of :func:`solve_poisson`: what a backend's pipeline gets.

    Every array is the caller's, in the caller's particle order, on every rank.
    """

    points: np.ndarray  # (n, d)
    f: np.ndarray
    volume: np.ndarray
    h: np.ndarray
    bc: BoundaryConditions
    kernel: str
    laplacian: str
    density: np.ndarray | None
    solver: SolverOptions  # the tolerance resolved to a number
    x0: np.ndarray | None
    periodic: Sequence[bool] | None = None
    box: tuple | None = None
    callback: Callable[[np.ndarray], None] | None = None

    @property
    def n(self) -> int:
        return self.points.shape[0]

    @property
    def support(self) -> float:
        """The kernel support kappa (in units of h)."""
        return get_kernel(self.kernel).support


def lonely_particles(counts: np.ndarray, dirichlet: np.ndarray) -> np.ndarray:
    """Indices of the particles without neighbours that need them (a Dirichlet row
    needs none)."""
    return np.flatnonzero((counts == 0) & ~dirichlet)


def lonely_error(lonely: np.ndarray, h: float, support: float) -> NeighbourError:
    """The error naming the particles `lonely` (caller's indices) alone in their
    kernel support; `h` is the first one's."""
    return NeighbourError(
        f"points: {particle_list(lonely)} without a neighbour within the kernel support "
        f"(radius {support * h:g} = {support:g} h at particle {int(lonely[0])}); increase h",
        lonely,
    )


def solve_poisson(
    points: np.ndarray,
    f: np.ndarray | float,
    *,
    volume: np.ndarray | float,
    h: np.ndarray | float,
    dirichlet: tuple | None = None,
    neumann: tuple | None = None,
    kernel: str = DEFAULT_KERNEL,
    laplacian: str = DEFAULT_LAPLACIAN,
    method: str = DEFAULT_METHOD,
    preconditioner: str = DEFAULT_PRECONDITIONER,
    rtol: float | str = DEFAULT_RTOL,
    atol: float = 0.0,
    maxiter: int | None = None,
    x0: np.ndarray | None = None,
    robin: tuple | None = None,
    density: np.ndarray | float | None = None,
    periodic: Sequence[bool] | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
    callback: Callable[[np.ndarray], None] | None = None,
    fallback: FallbackChain | None = None,
    backend: str = DEFAULT_BACKEND,
    options: Mapping[str, object] | None = None,
) -> PoissonResult:
    """Solve Lap u = f on particles with the SPH Laplacian.

    Parameters
    ----------
    points : array_like (n, d)
        Particle positions, d = 1, 2, 3.
    f : array_like (n,) or float
        Right-hand side of Lap u = f (unused at Dirichlet particles).
    volume : array_like (n,) or float
        V = m / rho.
    h : array_like (n,) or float
        Smoothing length(s); the kernel support is kappa * h.
    dirichlet : (mask, values), optional
        u = values on the masked particles.
    neumann : (mask, normals, values), optional
        grad u . n = values with outward unit normals (n, d).
    kernel, laplacian, method, preconditioner : str
        Names in ``KERNELS``, ``LAPLACIANS``, and the backend's methods and
        preconditioners (``SOLVERS``, ``PRECONDITIONERS`` for scipy); method and
        preconditioner default to isph's one solver configuration, QMR + AMG
        (:mod:`isph.poisson.defaults`, the scenes' too).
    rtol, atol, maxiter, x0, callback
        As in scipy.sparse.linalg: stop when ||b - A u|| <= max(rtol ||b||, atol).
        ``rtol="auto"``: the tolerance matched to the discretisation error
        estimated from the points, f and the Dirichlet data
        (:func:`isph.poisson.tolerance.auto_rtol`); the result's ``rtol`` holds it.
    robin : (mask, normals, distances, values), optional
        u + delta n . grad u = values (e.g. p = 0 a distance delta beyond a
        free-surface particle).
    density : array_like (n,), optional
        Needed by the ``variable_density`` Laplacian.
    periodic, box
        Periodic axes and the domain box (see :func:`isph.neighbours.find_neighbours`).
    fallback : FallbackChain, optional
        What to try when the requested solve fails (e.g.
        :data:`isph.poisson.fallback.DEFAULT_CHAIN`); the result's ``fallbacks``
        and ``message`` say what was used.  None: report the failure.  Its
        Krylov links run on `backend`; the petsc pipeline skips the direct link
        (see :mod:`isph.poisson.fallback`).
    backend : str
        ``"isph"`` (default: this process, isph's Krylov methods; ``"scipy"`` is
        its older name) or
        ``"petsc"``: the particles are split over the MPI ranks (one rank
        without ``mpiexec``), each rank assembles its own rows and PETSc
        solves; every rank passes all particles and gets the whole solution
        (:mod:`isph.poisson.distributed`).
    options : mapping, optional
        PETSc options (petsc backend only).

    Returns
    -------
    PoissonResult

    Raises
    ------
    NeighbourError
        Particles without a neighbour, or whose rows cannot be built (naming them,
        all in ``error.particles``).

    Notes
    -----
    The Dirichlet columns are eliminated into the right-hand side, so the
    system stays symmetric where the Laplacian is (see
    :mod:`isph.poisson.boundary`); problems with a part not anchored by a
    Dirichlet particle are gauged, never regularised with noise.
    """
    t_start = time.perf_counter()
    # Resolve names first so a typo fails before any work.
    engine = get_backend(backend)
    scheme = LAPLACIANS.get(laplacian)
    get_kernel(kernel)
    engine.check(method, preconditioner, options)
    if fallback is not None:
        fallback.plan(method, preconditioner, maxiter, backend=backend)  # checks its links
    x = as_points(points)
    n, d = x.shape
    if rtol == AUTO:
        rtol = auto_rtol(x, f, h=h, dirichlet=dirichlet, laplacian=laplacian, kernel=kernel,
                         periodic=periodic, box=box).rtol  # fmt: skip
    rtol = resolve_rtol(rtol, None, n)  # a number as it is; another string is refused here
    rho = as_field(density, n, "density", positive=True) if density is not None else None
    if scheme.needs_density and rho is None:
        raise InputError(f"laplacian {laplacian!r} needs density")
    setup = PoissonSetup(
        points=x, f=as_field(f, n, "f"), volume=as_field(volume, n, "volume", positive=True),
        h=as_field(h, n, "h", positive=True), bc=parse_boundary(n, d, dirichlet, neumann, robin),
        kernel=kernel, laplacian=laplacian, density=rho,
        solver=SolverOptions(method=method, preconditioner=preconditioner, rtol=rtol,
                             atol=atol, maxiter=maxiter, backend=backend, options=options,
                             fallback=fallback),
        x0=None if x0 is None else as_field(x0, n, "x0"), periodic=periodic, box=box,
        callback=callback,
    )  # fmt: skip
    res = engine.poisson(setup)
    res.rtol = rtol
    res.timings["total"] = time.perf_counter() - t_start
    return res


def _solve_here(setup: PoissonSetup) -> PoissonResult:
    """The isph backend's pipeline: global neighbour list, then :func:`solve_on_neighbours`."""
    t0 = time.perf_counter()
    s = setup
    nl = _neighbours(s.points, s.h, s.support, s.bc, s.periodic, s.box)
    t_nl = time.perf_counter() - t0
    res = solve_on_neighbours(
        nl, s.f, volume=s.volume, bc=s.bc, laplacian=s.laplacian, kernel=s.kernel,
        density=s.density, x0=s.x0, callback=s.callback, solver=s.solver,
    )  # fmt: skip
    res.timings = {"neighbours": t_nl, **res.timings}
    return res


def _neighbours(points, h, support, bc, periodic, box) -> NeighbourList:
    """The neighbour list of checked points; a particle alone in its support (and not
    a Dirichlet one, which needs no neighbour) is refused by name."""
    nl = find_neighbours(points, h, support=support, periodic=periodic, box=box)
    lonely = lonely_particles(nl.counts(), bc.dirichlet)
    if lonely.size:
        raise lonely_error(lonely, h[lonely[0]], support)
    return nl


def poisson_system(
    points: np.ndarray,
    *,
    volume: np.ndarray | float,
    h: np.ndarray | float,
    dirichlet: tuple | None = None,
    neumann: tuple | None = None,
    robin: tuple | None = None,
    kernel: str = DEFAULT_KERNEL,
    laplacian: str = DEFAULT_LAPLACIAN,
    density: np.ndarray | float | None = None,
    periodic: Sequence[bool] | None = None,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
) -> PoissonSystem:
    """Set up the SPH Poisson problem of `points` once, to solve it for many f.

    The arguments are :func:`solve_poisson`'s (without f and the solver's); then
    ``system.solve(f, x0=..., options=SolverOptions(...))`` per right-hand side, the
    matrix, the gauge and each preconditioner built once, and
    ``system.aspreconditioner()`` for other solvers (PyAMG's shape).

    >>> system = poisson_system(x, volume=v, h=h, dirichlet=(edge, g))  # doctest: +SKIP
    >>> u1, u2 = system.solve(f1).u, system.solve(f2).u  # doctest: +SKIP
    """
    scheme = LAPLACIANS.get(laplacian)
    k = get_kernel(kernel)
    x = as_points(points)
    n, d = x.shape
    rho = as_field(density, n, "density", positive=True) if density is not None else None
    if scheme.needs_density and rho is None:
        raise InputError(f"laplacian {laplacian!r} needs density")
    hh = as_field(h, n, "h", positive=True)
    bc = parse_boundary(n, d, dirichlet, neumann, robin)
    nl = _neighbours(x, hh, k.support, bc, periodic, box)
    return PoissonSystem(nl, volume=as_field(volume, n, "volume", positive=True), bc=bc,
                         laplacian=laplacian, kernel=kernel, density=rho)  # fmt: skip


def solve_on_neighbours(
    nl: NeighbourList,
    f: np.ndarray,
    *,
    volume: np.ndarray,
    bc: BoundaryConditions,
    laplacian: str = DEFAULT_LAPLACIAN,
    kernel: str = DEFAULT_KERNEL,
    density: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    callback: Callable[[np.ndarray], None] | None = None,
    solver: SolverOptions | None = None,
) -> PoissonResult:
    """The stages of :func:`solve_poisson` after the neighbour search: one
    :class:`~isph.poisson.system.PoissonSystem` set up on `nl` and solved once with
    `solver` (:class:`~isph.poisson.options.SolverOptions`; its defaults when None),
    the set-up counted in the result's ``assembly`` time.  To solve the same
    particles for several right-hand sides, keep the system and call its ``solve``.

    The solver's ``fallback`` (a :class:`~isph.poisson.fallback.FallbackChain`) takes
    over a solve that fails; the links used are in ``result.fallbacks``.  Its
    ``backend`` and ``options`` choose who solves the assembled system
    (:func:`isph.poisson.solve`): with ``"petsc"`` under ``mpiexec``, every rank holds
    the same system and PETSc spreads its rows over the ranks.
    """
    t_start = time.perf_counter()
    system = PoissonSystem(nl, volume=volume, bc=bc, laplacian=laplacian, kernel=kernel,
                           density=density)  # fmt: skip
    res = system.solve(f, x0=x0, options=solver or SolverOptions(), callback=callback)
    res.timings["assembly"] += system.setup_seconds
    res.timings["total"] = time.perf_counter() - t_start
    return res


BACKENDS.add(
    "isph",
    Backend(
        "isph", solve=solve_scipy, poisson=_solve_here, methods=SOLVERS,
        preconditioners=PRECONDITIONERS, prebuilt_preconditioners=True, takes_operators=True,
    ),
)  # fmt: skip
BACKENDS.alias("scipy", "isph")  # the backend's name until 2026-12-25 (scene files keep it)
