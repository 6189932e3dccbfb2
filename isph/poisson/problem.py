"""`solve_poisson`: particles + f + boundary conditions -> PoissonResult.

Pipeline: check the arguments -> neighbour search -> Laplacian and boundary rows straight
into CSR -> gauge of floating components -> preconditioned Krylov solve ->
zero-mean gauge.  Every stage is timed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..arguments import as_field, as_points
from ..errors import InputError, NeighbourError, particle_list
from ..kernels import DEFAULT_KERNEL, get_kernel
from ..neighbours import NeighbourList, find_neighbours
from ..operators import gradient
from .backends import BACKENDS, DEFAULT_BACKEND, Backend, get_backend
from .boundary import (
    ROW_DIRICHLET,
    BoundaryConditions,
    assemble_system,
    floating_gauge,
    parse_boundary,
    pinned,
    source_direction,
)
from .defaults import DEFAULT_METHOD, DEFAULT_PRECONDITIONER, DEFAULT_RTOL
from .fallback import ChainedSolves, FallbackChain
from .floating import CsrPinned, solve_floating
from .laplacian import DEFAULT_LAPLACIAN, LAPLACIANS, LaplacianOperators
from .preconditioners import PRECONDITIONERS
from .solvers import SOLVERS, SolveResult, safe_norm, solve, solve_scipy
from .tolerance import AUTO, auto_rtol, resolve_rtol

__all__ = [
    "PoissonResult",
    "PoissonSetup",
    "check_rows",
    "lonely_error",
    "lonely_particles",
    "solve_on_neighbours",
    "solve_poisson",
    "with_dirichlet_values",
]


@dataclass
class PoissonResult:
    """Solution of an SPH Poisson problem and what it cost.

    Attributes
    ----------
    u : ndarray (n,)
        The solution (zero volume-weighted mean on floating components).
    converged : bool
        True only if ``residual_norm <= rtol`` (or the absolute residual meets atol).
    iterations : int
        Krylov iterations spent: the main solve, plus on floating problems
        without a closed-form source shift the second solve and any polish.
    residual_norm : float
        ``norm(rhs - matrix @ u) / norm(rhs[~dirichlet])``, recomputed after the
        solve.  The Dirichlet rows (u_i = g_i, exactly satisfied) are left out
        of the reference: their values carry the units of u, the other rows
        those of Lap u, so with them a domain of size 1e10 "converged" at the
        initial guess (its rows' data were 1e-20 of the Dirichlet values).
    residuals : ndarray
        Relative residual history of the main solve.
    timings : dict
        Seconds spent in ``neighbours``, ``assembly``, ``preconditioner``,
        ``solve`` and the ``total``.
    matrix : scipy.sparse.csr_matrix (n, n) or None
        The full system solved, Dirichlet rows (identity) included.  None from
        the petsc backend's pipeline, whose matrix lives spread over the ranks.
    rhs : ndarray (n,)
        Its right-hand side (Dirichlet columns eliminated, the incompatible
        part of a floating problem removed).  On floating problems the system
        is the pinned one: one identity row per floating component, holding
        the solution's value there (see :mod:`isph.poisson.boundary`).
    compatibility_defect : float or None
        For singular (floating) problems, ||lambda c|| / ||b||: the share of the
        data removed as a uniform source shift to make it compatible; None when
        every particle is anchored by a Dirichlet or Robin row.
    dirichlet : ndarray (n,) of bool
        The Dirichlet rows (left out of the residual's reference).
    fallbacks : list of str
        The fallback links a solve needed (``fallback=`` chain), in order; empty
        when the requested method and preconditioner converged.
    """

    u: np.ndarray
    converged: bool
    iterations: int
    residual_norm: float
    residuals: np.ndarray
    timings: dict[str, float]
    matrix: sp.csr_matrix | None
    rhs: np.ndarray
    method: str
    preconditioner: str
    kernel: str
    laplacian: str
    compatibility_defect: float | None = None
    message: str = ""
    fallbacks: list[str] = field(default_factory=list)
    dirichlet: np.ndarray | None = field(default=None, repr=False)  # mask of the Dirichlet rows
    neighbours: NeighbourList | None = field(default=None, repr=False)
    volume: np.ndarray | None = field(default=None, repr=False)
    auxiliary: np.ndarray | None = field(default=None, repr=False)  # gauge solve, for warm starts
    rtol: float | None = None  # the tolerance solved to (rtol="auto" resolved)

    def gradient(self) -> np.ndarray:
        """Gradient of u, shape (n, d) (e.g. E = -grad phi), with the Laplacian's own
        consistency: the Bonet-Lok corrected SPH gradient for the radial schemes,
        the quadratic least-squares gradient for ``consistent``."""
        if self.neighbours is None or self.volume is None:
            raise InputError("this result holds no neighbour list to take a gradient on")
        w = LAPLACIANS.get(self.laplacian).gradient(self.neighbours, self.volume, self.kernel)
        return gradient(self.neighbours, w, self.u)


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
    method: str
    preconditioner: str
    rtol: float
    atol: float
    maxiter: int | None
    x0: np.ndarray | None
    periodic: Sequence[bool] | None = None
    box: tuple | None = None
    callback: Callable[[np.ndarray], None] | None = None
    options: Mapping[str, object] | None = None
    fallback: FallbackChain | None = None

    @property
    def n(self) -> int:
        return self.points.shape[0]

    @property
    def support(self) -> float:
        """The kernel support kappa (in units of h)."""
        return get_kernel(self.kernel).support

    def solver_settings(self) -> dict:
        """The Krylov settings, as keywords of :func:`isph.poisson.solve`."""
        return dict(
            method=self.method, rtol=self.rtol, atol=self.atol, maxiter=self.maxiter,
            options=self.options,
        )  # fmt: skip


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
        ``"scipy"`` (default: this process, isph's Krylov methods) or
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
        kernel=kernel, laplacian=laplacian, density=rho, method=method,
        preconditioner=preconditioner, rtol=rtol, atol=atol, maxiter=maxiter,
        x0=None if x0 is None else as_field(x0, n, "x0"), periodic=periodic, box=box,
        callback=callback, options=options, fallback=fallback,
    )  # fmt: skip
    res = engine.poisson(setup)
    res.rtol = rtol
    res.timings["total"] = time.perf_counter() - t_start
    return res


def _solve_here(setup: PoissonSetup) -> PoissonResult:
    """The scipy backend's pipeline: global neighbour list, then :func:`solve_on_neighbours`."""
    t0 = time.perf_counter()
    s = setup
    nl = find_neighbours(s.points, s.h, support=s.support, periodic=s.periodic, box=s.box)
    t_nl = time.perf_counter() - t0
    lonely = lonely_particles(nl.counts(), s.bc.dirichlet)
    if lonely.size:
        raise lonely_error(lonely, s.h[lonely[0]], s.support)
    res = solve_on_neighbours(
        nl, s.f, volume=s.volume, bc=s.bc, laplacian=s.laplacian, kernel=s.kernel,
        density=s.density, preconditioner=s.preconditioner, x0=s.x0, callback=s.callback,
        fallback=s.fallback, **s.solver_settings(),
    )  # fmt: skip
    res.timings = {"neighbours": t_nl, **res.timings}
    return res


def solve_on_neighbours(
    nl: NeighbourList,
    f: np.ndarray,
    *,
    volume: np.ndarray,
    bc: BoundaryConditions,
    laplacian: str = DEFAULT_LAPLACIAN,
    kernel: str = DEFAULT_KERNEL,
    density: np.ndarray | None = None,
    method: str = "qmr",
    preconditioner: str = "jacobi",
    rtol: float = 1e-8,
    atol: float = 0.0,
    maxiter: int | None = None,
    x0: np.ndarray | None = None,
    callback: Callable[[np.ndarray], None] | None = None,
    ops: LaplacianOperators | None = None,
    aux_x0: np.ndarray | None = None,
    reuse: dict | None = None,
    fallback: FallbackChain | None = None,
    backend: str = DEFAULT_BACKEND,
    options: Mapping[str, object] | None = None,
) -> PoissonResult:
    """The stages of :func:`solve_poisson` after the neighbour search.

    For callers that hold checked arrays and a neighbour list already (the
    simulator, once per time step).  `ops` may be passed when the caller has
    built the scheme's operators itself (with the same `bc`).  On floating
    problems solved with a second (gauge) solve, its solution is returned as
    ``result.auxiliary`` and `aux_x0` warm-starts it (the next time step).
    `reuse` (a dict kept by the caller) keeps the preconditioner between calls:
    it is rebuilt when the matrix size changes or after ``reuse["max_age"]``
    calls (default 10); a time step's matrix differs little from the last one's,
    so an older factorisation still preconditions it well.
    `fallback` (a :class:`~isph.poisson.fallback.FallbackChain`) takes over a
    solve that fails; the links used are in ``result.fallbacks``.  `backend`
    and `options` choose who solves the assembled system
    (:func:`isph.poisson.solve`): with ``"petsc"`` under ``mpiexec``, every
    rank holds the same system and PETSc spreads its rows over the ranks.

    The Krylov solve runs on the homogeneous form: Dirichlet rows and their start
    values zeroed (the rows are decoupled identity rows, so their unknowns stay
    0), then u = g is put back.  So rtol is relative to the data of the rows
    with unknowns; see ``PoissonResult.residual_norm``.
    """
    t_start = time.perf_counter()
    scheme = LAPLACIANS.get(laplacian)
    k = get_kernel(kernel)
    timings: dict[str, float] = {}
    if ops is None:
        ops = scheme.build(nl, volume, density, k, bc, bool(bc.robin.any()))
    A, b = assemble_system(nl, ops, bc, f)
    check_rows(A, bc.kind, nl.h, volume)
    system = _fixed_system(reuse, nl, ops, bc)
    if "gauge" not in system:
        system["gauge"] = floating_gauge(nl, bc)
    gauge = system["gauge"]
    timings["assembly"] = time.perf_counter() - t_start

    dirichlet = bc.dirichlet
    u0 = np.zeros(nl.n) if x0 is None else np.array(x0, dtype=np.float64)
    u0[dirichlet] = 0.0  # the homogeneous form (see the docstring)
    callback = with_dirichlet_values(callback, dirichlet, bc.values[dirichlet])
    krylov = _Krylov(
        dict(method=method, rtol=rtol, atol=atol, maxiter=maxiter, backend=backend,
             options=options),
        fallback,
    )  # fmt: skip
    defect = aux = None
    if gauge is None:
        precond, t_pc = krylov.preconditioner(A, preconditioner, reuse)
        res = krylov.solve(A, np.where(dirichlet, 0.0, b), precond, u0, callback)
        u, iterations = res.x, res.iterations
        timings["preconditioner"] = res.timings["preconditioner"] + t_pc
        timings["solve"] = res.timings["solve"]
    else:
        y = ops.left_null if not bc.neumann[gauge.floating].any() else None
        f_coef = ops.neumann.f_coef if ops.neumann is not None else 0.0
        A, sol = _solve_floating(
            A, b, gauge, source_direction(bc, f_coef), y, volume, u0, preconditioner,
            krylov, callback, timings, aux_x0, reuse, system, dirichlet,
        )  # fmt: skip
        u, b, res, iterations = sol.u, sol.rhs, sol.main, sol.iterations
        defect, aux = sol.defect, sol.auxiliary
    u[dirichlet] = bc.values[dirichlet]

    bnorm = safe_norm(b[~dirichlet])  # ||b||^2 must not overflow nor underflow (see solve)
    rnorm = safe_norm(b - A @ u)
    residual = rnorm / bnorm if bnorm > 0 else rnorm
    converged = bool(rnorm <= max(rtol * bnorm, atol))
    timings["total"] = time.perf_counter() - t_start
    return PoissonResult(
        u=u,
        converged=converged,
        iterations=iterations,
        residual_norm=residual,
        residuals=res.residuals,
        timings=timings,
        matrix=A,
        rhs=b,
        method=res.method if krylov.fallbacks else method,
        preconditioner=_name(res.preconditioner if krylov.fallbacks else preconditioner),
        kernel=k.name,
        laplacian=scheme.name,
        compatibility_defect=defect,
        message=res.message,
        fallbacks=krylov.fallbacks,
        dirichlet=dirichlet,
        neighbours=nl,
        volume=volume,
        auxiliary=aux,
    )


class _Krylov:
    """The solves of one Poisson problem: plain, or through a fallback chain.

    With a chain, a preconditioner that cannot be built makes the requested
    solve fail like any other link (the chain goes on), and the solves after the
    first start at the link that solved it (:class:`~isph.poisson.fallback.ChainedSolves`).
    ``fallbacks`` collects the links used.  A backend that builds its own
    preconditioners (petsc) gets the preconditioner's name, never a built one.
    """

    def __init__(self, settings: dict, chain: FallbackChain | None) -> None:
        self.settings, self.chain = settings, chain
        self.chained = None if chain is None else ChainedSolves(chain)
        self.prebuilt = BACKENDS.get(settings["backend"]).prebuilt_preconditioners

    @property
    def fallbacks(self) -> list[str]:
        return [] if self.chained is None else self.chained.fallbacks

    def preconditioner(self, A, name, reuse):
        """(preconditioner, a deferred build, or the name; set-up seconds)."""
        if self.chain is None or not self.prebuilt:
            return _preconditioner(A, name, reuse, self.prebuilt)
        return _Deferred(A, name, reuse), 0.0

    def solve(self, A, b, precond, x0, callback) -> SolveResult:
        if self.chain is None:
            return solve(A, b, preconditioner=precond, x0=x0, callback=callback, **self.settings)
        deferred = isinstance(precond, _Deferred)
        return self.chained.record(self.chain.solve(
            A, b, preconditioner=precond.name if deferred else precond,
            build=precond if deferred else None, x0=x0, callback=callback,
            start=self.chained.start, **self.settings,
        ))  # fmt: skip


class _Deferred:
    """A preconditioner built when the chain first asks for it (then kept)."""

    def __init__(self, A, name, reuse) -> None:
        self.A, self.reuse = A, reuse
        self.name = _name(name)
        self._spec, self._built = name, None

    def __call__(self):
        if self._built is None:
            self._built = _preconditioner(self.A, self._spec, self.reuse)[0]
        return self._built


def _name(preconditioner) -> str:
    return preconditioner if isinstance(preconditioner, str) else "custom"


def with_dirichlet_values(
    callback: Callable[[np.ndarray], None] | None, dirichlet: np.ndarray, values: np.ndarray
) -> Callable[[np.ndarray], None] | None:
    """`callback` fed the iterates of the homogeneous form with the Dirichlet values
    put back (as the caller expects them); `callback` itself if there are none."""
    if callback is None or not dirichlet.any():
        return callback

    def full(xk: np.ndarray) -> None:
        out = xk.copy()
        out[dirichlet] = values
        callback(out)

    return full


def check_rows(A: sp.csr_matrix, kind: np.ndarray, h: np.ndarray, volume: np.ndarray,
               index: np.ndarray | None = None) -> None:  # fmt: skip
    """Refuse systems that no solver can solve, naming the particles.

    * non-finite entries: lengths out of the range of float64 (the Laplacian
      scales like 1/h^2 times volume / h^d);
    * an empty row (after the zeros are dropped): every neighbour in the support
      coincides with the particle (distance 0) or sits where the kernel gradient
      vanishes, so the row is zero and the matrix singular.

    Parameters
    ----------
    A : csr_matrix
        Rows of the assembled system.
    kind, h, volume : ndarray
        Each row's kind and its particle's h and volume.
    index : ndarray, optional
        Each row's particle in the caller's numbering (None: the row number),
        for the petsc pipeline, whose ranks hold a block of rows each.

    Raises
    ------
    InputError
        A non-finite coefficient (naming h and volume).
    NeighbourError
        Empty rows, naming the particles (all in ``error.particles``).
    """
    name = (lambda i: i) if index is None else (lambda i: int(index[i]))
    bad = ~np.isfinite(A.data)
    if bad.any():
        i = int(np.searchsorted(A.indptr, int(np.argmax(bad)), side="right") - 1)
        raise InputError(
            f"h, volume: the equation of particle {name(i)} has a non-finite coefficient "
            f"(h = {h[i]:g}, volume = {volume[i]:g}): lengths of this size overflow "
            "float64; rescale the problem (e.g. to h ~ 1)"
        )
    empty = np.flatnonzero((np.diff(A.indptr) == 0) & (kind != ROW_DIRICHLET))
    if empty.size:
        named = empty if index is None else index[empty]
        raise NeighbourError(
            f"points: the equations of {particle_list(named)} have no non-zero coefficient: "
            "their neighbours coincide with them (distance 0) or sit where the kernel "
            f"gradient vanishes, or the coefficients underflow (h = {h[empty[0]]:g}); "
            "move coincident particles apart or rescale the problem",
            named,
        )


def _preconditioner(M: sp.csr_matrix, name, reuse: dict | None, prebuilt: bool = True):
    """(preconditioner, set-up seconds): a name is built, or reused from `reuse`.

    A backend that builds its own preconditioners (``prebuilt`` False: petsc)
    gets the name.
    """
    if not isinstance(name, str) or not prebuilt:
        return name, 0.0
    t0 = time.perf_counter()
    if reuse is not None:
        entry = reuse.get("preconditioner")
        if (
            entry is not None
            and entry["name"] == name
            and tuple(entry["shape"]) == M.shape
            and entry["age"] < reuse.get("max_age", 10)
        ):
            entry["age"] += 1
            if entry["object"] is None:  # restored from a checkpoint: rebuild the same one
                entry["object"] = PRECONDITIONERS.get(name)(entry["matrix"])
                return entry["object"], time.perf_counter() - t0
            return entry["object"], 0.0
    P = PRECONDITIONERS.get(name)(M)
    if reuse is not None:
        reuse["preconditioner"] = {
            "name": name, "shape": M.shape, "age": 0, "object": P, "matrix": M.copy()
        }  # fmt: skip
    return P, time.perf_counter() - t0


def _fixed_system(reuse: dict | None, nl, ops, bc) -> dict:
    """What depends only on the matrix (gauge, pinned matrices), kept in
    ``reuse["_system"]`` while the caller passes the same neighbour list and
    operators objects with the same row kinds (a fixed frame); a fresh dict
    otherwise.  The leading underscore keeps it out of checkpoints: it is
    rebuilt, identically, after a restart."""
    if reuse is None:
        return {}
    entry = reuse.get("_system")
    if (
        entry is None
        or entry["nl"] is not nl  # identity: the entry holds them, so ids stay unique
        or entry["ops"] is not ops
        or not np.array_equal(entry["kind"], bc.kind)
        or not np.array_equal(entry["normals"], bc.normals)
        or not np.array_equal(entry["distance"], bc.distance)
    ):
        entry = {"nl": nl, "ops": ops, "kind": bc.kind.copy(), "normals": bc.normals.copy(),
                 "distance": bc.distance.copy()}  # fmt: skip
        reuse["_system"] = entry
    return entry


def _solve_floating(
    A, b, gauge, c, y, v, u0, preconditioner, krylov, callback, timings, aux_x0, reuse=None,
    system=None, dirichlet=None,
):  # fmt: skip
    """Pinned solve(s) of a floating problem with CSR matrices; see :mod:`.floating`.

    Returns (reported matrix, FloatingSolution).
    """
    t0 = time.perf_counter()
    system = {} if system is None else system
    if "pinned" not in system:
        system["pinned"] = pinned(A, gauge.pins, symmetric=True), pinned(A, gauge.pins)
    A_pin, A_report = system["pinned"]
    t1 = time.perf_counter()
    precond, timings["preconditioner"] = krylov.preconditioner(A_pin, preconditioner, reuse)
    timings["assembly"] += t1 - t0

    def pinned_solve(rhs, x0, cb):
        return krylov.solve(A_pin, rhs, precond, x0, cb)

    sol = solve_floating(
        CsrPinned(A, A_pin, gauge, pinned_solve), gauge, b, c, y, v, u0, krylov.settings["rtol"],
        callback, aux_x0, dirichlet,
    )  # fmt: skip
    timings["solve"] = sol.solve_seconds
    return A_report, sol


BACKENDS.add(
    "scipy",
    Backend(
        "scipy", solve=solve_scipy, poisson=_solve_here, methods=SOLVERS,
        preconditioners=PRECONDITIONERS, prebuilt_preconditioners=True, takes_operators=True,
    ),
)  # fmt: skip
