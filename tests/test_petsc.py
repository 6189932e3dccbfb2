"""The petsc backend against independent references: scipy's direct solve, the scipy
backend, on one process and on two MPI ranks (``mpiexec -n 2 tests/mpi_solve.py``).

Skipped with the reason when petsc4py or mpi4py is missing; under CI (``CI``
set, as ``.ci/run`` runs) a missing backend is an error instead, so the CI run
cannot pass without running these.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from isph.apps.scenes import cavity
from isph.errors import InputError, UnknownNameError
from isph.flow.projection.pressure_operator import PressureOperator
from isph.flow.scene import Scene, SolverSettings
from isph.flow.simulation import Simulation
from isph.kernels import KERNELS
from isph.neighbours import find_neighbours
from isph.poisson import ConvergenceWarning, solve, solve_poisson
from isph.poisson.boundary import parse_boundary
from isph.poisson.fallback import DEFAULT_CHAIN, DirectLink, FallbackChain, KrylovLink
from isph.poisson.gallery import box_problem
from isph.poisson.options import SolverOptions
from isph.poisson.petsc import KSP_TYPES, PC_TYPES, missing
from isph.poisson.preconditioners import PRECONDITIONERS
from isph.poisson.system import PoissonSystem

MISSING = missing() or ("" if shutil.which("mpiexec") else "mpiexec is not on PATH")
if MISSING and os.environ.get("CI"):
    raise RuntimeError(f"CI must run the PETSc tests, but {MISSING}")
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"petsc backend unavailable: {MISSING}")

import mpi_solve  # noqa: E402  (beside this file; pytest puts tests/ on sys.path)

RTOL = mpi_solve.RTOL
#: ||u_petsc - u_scipy|| / ||u_scipy|| allowed when both meet RTOL = 1e-10 (measured
#: up to 3e-11 on the Poisson problems, 3e-9 on the matrices of the method x
#: preconditioner test)
AGREE = 1e-7


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@functools.cache
def _system(kind: str):
    """(A, b) of an SPH Poisson system: symmetric (brookshaw, Dirichlet) or not (consistent)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        if kind == "symmetric":
            p = box_problem(2, 14, disorder="jittered")
            res = solve_poisson(**p.arguments(), maxiter=1)
        else:
            p = box_problem(2, 14, disorder="jittered", boundary="mixed")
            res = solve_poisson(**p.arguments(), laplacian="consistent", maxiter=1)
    return res.matrix.tocsr(), res.rhs


@pytest.mark.parametrize("preconditioner", PC_TYPES.names())
@pytest.mark.parametrize("method", KSP_TYPES.names())
@pytest.mark.parametrize("kind", ["symmetric", "nonsymmetric"])
def test_every_method_and_preconditioner_meets_the_true_residual(
    kind: str, method: str, preconditioner: str
) -> None:
    A, b = _system(kind)
    refused = {("cg", "nonsymmetric"): "needs a symmetric matrix",
               ("bicg", "hypre"): "applies the transposed preconditioner"}  # fmt: skip
    why = refused.get((method, kind)) or refused.get((method, preconditioner))
    if why:
        with pytest.raises(InputError, match=why):
            solve(A, b, method=method, preconditioner=preconditioner, backend="petsc")
        return
    res = solve(A, b, method=method, preconditioner=preconditioner, rtol=RTOL, backend="petsc")
    x = spla.spsolve(A.tocsc(), b)
    assert res.converged, res.message
    assert res.residual_norm <= RTOL
    assert res.residual_norm == pytest.approx(np.linalg.norm(b - A @ res.x) / np.linalg.norm(b))
    assert len(res.residuals) == res.iterations + 1
    assert _relative(res.x, x) < AGREE


@pytest.mark.parametrize("case", list(mpi_solve.CASES))
def test_one_process_matches_the_scipy_backend(case: str) -> None:
    make, settings = mpi_solve.CASES[case]
    p = make()
    petsc = solve_poisson(**p.arguments(), **settings, rtol=RTOL, backend="petsc")
    scipy = _scipy_solution(case)
    _check_agreement(p, petsc.u, petsc.compatibility_defect, scipy)
    assert petsc.converged and petsc.residual_norm <= RTOL
    assert petsc.matrix is None and petsc.rhs.shape == (p.n,)


@functools.cache
def _scipy_solution(case: str):
    """The scipy backend on the same problem (AMG where PETSc uses BoomerAMG)."""
    make, settings = mpi_solve.CASES[case]
    pc = settings["preconditioner"]
    settings = dict(settings, preconditioner=pc if pc in PRECONDITIONERS else "amg")
    res = solve_poisson(**make().arguments(), **settings, rtol=RTOL)
    assert res.converged
    return res


def _check_agreement(p, u: np.ndarray, defect: float | None, scipy) -> None:
    assert _relative(u, scipy.u) < AGREE
    assert p.error(u) == pytest.approx(p.error(scipy.u), rel=1e-6)
    if p.floating:  # gauged as the scipy path: the same shift, a zero mean
        assert defect == pytest.approx(scipy.compatibility_defect, rel=1e-6)
        v = np.broadcast_to(p.volume, u.shape)
        assert abs(v @ u) < 1e-12 * (v @ np.abs(u))
    else:
        assert defect is None and scipy.compatibility_defect is None


@pytest.fixture(scope="module")
def two_ranks(tmp_path_factory) -> dict:
    """The results of ``mpiexec -n 2 python tests/mpi_solve.py``."""
    out = tmp_path_factory.mktemp("mpi") / "two_ranks.npz"
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1")  # fmt: skip
    run = subprocess.run(
        ["mpiexec", "-n", "2", sys.executable, mpi_solve.__file__, str(out)],
        env=env, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("case", list(mpi_solve.CASES))
def test_two_ranks_match_the_scipy_backend(two_ranks: dict, case: str) -> None:
    p = mpi_solve.CASES[case][0]()
    assert int(two_ranks["ranks"]) == 2
    u = two_ranks[f"{case}/u"]
    defect = float(two_ranks[f"{case}/defect"])
    _check_agreement(p, u, None if np.isnan(defect) else defect, _scipy_solution(case))
    assert bool(two_ranks[f"{case}/converged"]) and float(two_ranks[f"{case}/residual"]) <= RTOL
    assert float(two_ranks[f"{case}/spread"]) == 0.0  # every rank holds the same solution


def test_two_ranks_solve_a_given_matrix(two_ranks: dict) -> None:
    p = box_problem(2, 16, disorder="jittered", boundary="mixed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        system = solve_poisson(**p.arguments(), laplacian="consistent", maxiter=1)
    x = spla.spsolve(system.matrix.tocsc(), system.rhs)
    assert bool(two_ranks["matrix/converged"]) and float(two_ranks["matrix/residual"]) <= RTOL
    assert _relative(two_ranks["matrix/x"], x) < AGREE


@pytest.mark.parametrize("method", ["cg", "qmr", "bicg"])
def test_an_operator_is_solved_matrix_free(method: str) -> None:
    """An Operator goes to PETSc as a shell matrix (never assembled: ``Unassembled``
    raises) with the preconditioner built from its approximation, and the solution
    is the direct solve's (bicg: the shell's transposed product)."""
    A, b = mpi_solve.operator_case()
    pc = "jacobi" if method == "bicg" else "amg"
    res = solve(mpi_solve.Unassembled(A), b, method=method, preconditioner=pc, rtol=RTOL,
                backend="petsc")  # fmt: skip
    assert res.converged and res.residual_norm <= RTOL
    assert _relative(res.x, spla.spsolve(A.tocsc(), b)) < AGREE


def test_two_ranks_solve_an_operator_matrix_free(two_ranks: dict) -> None:
    A, b = mpi_solve.operator_case()
    assert bool(two_ranks["operator/converged"])
    assert float(two_ranks["operator/residual"]) <= RTOL
    assert _relative(two_ranks["operator/x"], spla.spsolve(A.tocsc(), b)) < AGREE


def test_an_error_on_one_rank_is_raised_on_every_rank(two_ranks: dict) -> None:
    lonely = int(two_ranks["lonely_index"])
    assert f"particle {lonely} without a neighbour" in str(two_ranks["lonely"])
    assert two_ranks["lonely_particles"].tolist() == [lonely]  # rank 1's error, on rank 0


@pytest.mark.parametrize("restart", [3, 30])
@pytest.mark.parametrize("kind", ["symmetric", "nonsymmetric"])
def test_gmres_is_isph_gmres(kind: str, restart: int) -> None:
    """Right-preconditioned GMRES(m) + Jacobi is the same algorithm in both backends:
    the same iterations to the same true-residual test (measured equal: 123 and 47
    on the symmetric system, 114 and 59 on the other)."""
    A, b = _system(kind)
    same = dict(method="gmres", preconditioner="jacobi", restart=restart, rtol=RTOL)
    ours = solve(A, b, **same)
    theirs = solve(A, b, **same, backend="petsc")
    assert theirs.iterations == ours.iterations
    assert _relative(theirs.x, ours.x) < AGREE


def test_options_reach_petsc() -> None:
    A, b = _system("nonsymmetric")
    # an exact (LU) preconditioner: right-preconditioned GMRES converges in one iteration
    res = solve(A, b, method="gmres", rtol=RTOL, backend="petsc", options={"pc_type": "lu"})
    assert res.converged and res.iterations == 1
    with pytest.raises(InputError, match="'ksp_rtol' is set by the argument 'rtol'"):
        solve(A, b, backend="petsc", options={"-ksp_rtol": 1e-3})
    with pytest.raises(InputError, match=r"options\['pc_type'\] must be"):
        solve(A, b, backend="petsc", options={"pc_type": ["lu"]})
    with pytest.raises(InputError, match="backend='isph' takes none"):
        solve(A, b, options={"pc_type": "lu"})


def test_maxiter_x0_and_callback_follow_scipy_conventions() -> None:
    A, b = _system("symmetric")
    with pytest.warns(ConvergenceWarning, match="not converged after 1 iterations"):
        one = solve(A, b, method="bicgstab", maxiter=1, backend="petsc")
    assert one.iterations == 1 and not one.converged and one.residual_norm > RTOL
    x = spla.spsolve(A.tocsc(), b)
    x0 = x.copy()
    exact = solve(A, b, x0=x0, rtol=1e-6, backend="petsc")
    assert exact.iterations == 0 and exact.converged
    np.testing.assert_array_equal(x0, x)  # not overwritten
    seen: list[np.ndarray] = []
    res = solve(A, b, method="gmres", rtol=RTOL, callback=lambda xk: seen.append(xk.copy()),
                backend="petsc")  # fmt: skip
    assert len(seen) == res.iterations
    assert _relative(seen[-1], res.x) < 1e-12
    zero = solve(A, np.zeros_like(b), backend="petsc")
    assert zero.converged and not zero.x.any()


def test_bad_names_list_the_valid_ones() -> None:
    A, b = _system("symmetric")
    with pytest.raises(UnknownNameError, match="valid PETSc solver names are: qmr, cg, gmres"):
        solve(A, b, method="tfqmr", backend="petsc")
    with pytest.raises(UnknownNameError, match="none, jacobi, ilu, ic, amg, hypre"):
        solve(A, b, preconditioner="gamg", backend="petsc")
    with pytest.raises(UnknownNameError, match="valid preconditioner names are: none, jacobi"):
        solve(A, b, preconditioner="hypre")  # scipy has no BoomerAMG
    with pytest.raises(InputError, match="must be a name in backend 'petsc'"):
        solve(A, b, preconditioner=PRECONDITIONERS.get("jacobi")(A), backend="petsc")
    p = box_problem(2, 8, boundary="mixed")
    with pytest.raises(InputError, match="needs a symmetric matrix"):
        solve_poisson(**p.arguments(), laplacian="consistent", method="cg", backend="petsc")


def test_scene_names_the_backend() -> None:
    def scene(**solver) -> Scene:
        return Scene.from_dict({
            "name": "box", "dim": 2, "dx": 0.1, "domain": [[0, 0], [1, 1]],
            "fluid": [{"lo": [0, 0], "hi": [1, 1]}], "solver": solver,
        })  # fmt: skip

    s = scene(backend="petsc", method="bicgstab", preconditioner="hypre")
    assert s.solver == SolverSettings(method="bicgstab", preconditioner="hypre", backend="petsc")
    assert Scene.from_dict(s.to_dict()).solver.backend == "petsc"
    with pytest.raises(UnknownNameError, match="valid preconditioner names are"):
        scene(preconditioner="hypre")
    with pytest.raises(UnknownNameError, match="valid backend names are: isph, petsc"):
        scene(backend="trilinos")


def _cavity_run(steps: int, **solver) -> Simulation:
    """`steps` steps of the Lagrangian lid-driven cavity (nx = 12, Re = 100), both
    solves of a step (pressure and density relaxation) to CAVITY_RTOL."""
    scene = cavity.make_scene(nx=12, re=100.0, t_end=1.0)
    scene.solver = dataclasses.replace(scene.solver, rtol=CAVITY_RTOL, **solver)
    scene.effects["density_relaxation"] = {**scene.effects["density_relaxation"],
                                           "rtol": CAVITY_RTOL}  # fmt: skip
    sim = Simulation(scene)
    for _ in range(steps):
        sim.step()
    return sim


#: the cavity runs' solver tolerance, and how far the scipy and PETSc runs may drift
#: apart in 8 steps: below the tolerance (measured with GAMG and BoomerAMG alike:
#: 4e-15 in x, 1.5e-13 in v, 7e-12 in p; each step's operators depend on the
#: positions, which carry the solves' differences forward)
CAVITY_RTOL = 1e-10
CAVITY_AGREE = 1e-9


@pytest.mark.parametrize("preconditioner", ["amg", "hypre"])
def test_a_cavity_run_through_petsc_matches_the_scipy_run(preconditioner: str, monkeypatch) -> None:
    """Eight steps of the Lagrangian cavity with SolverSettings(backend="petsc"): the
    step's K dp = b goes to PETSc matrix-free (a shell matrix: K is never assembled)
    with TFQMR and GAMG or BoomerAMG of the compact Laplacian S, built by PETSc (the
    step's preconditioner cache builds nothing), and the flow matches the scipy run
    (isph's QMR + AMG of S) to the solver tolerance."""
    scipy = _cavity_run(8)

    def assembled(self):
        raise AssertionError("K was assembled for PETSc")

    monkeypatch.setattr(PressureOperator, "tocsr", assembled)
    petsc = _cavity_run(8, backend="petsc", preconditioner=preconditioner)
    assert petsc.step_state.preconditioner.matrix is None  # nothing built for PETSc
    assert scipy.step_state.preconditioner.matrix is not None
    assert all(r.converged and r.residual <= CAVITY_RTOL for r in petsc.records)
    assert all(r.fallbacks == [] for r in petsc.records + scipy.records)
    assert [r.t for r in petsc.records] == pytest.approx([r.t for r in scipy.records])
    for name in ("x", "v", "p"):
        a, b = getattr(petsc.particles, name), getattr(scipy.particles, name)
        assert _relative(a, b) < CAVITY_AGREE, name
    assert petsc.summary()["solver"]["backend"] == "petsc"


def test_a_cavity_step_falls_back_through_petsc() -> None:
    """maxiter = 2: PETSc's TFQMR cannot converge, the scene's chain hands each step to
    PETSc's GMRES + ILU, and the flow is the one solved with GMRES + ILU throughout."""
    chained = _cavity_run(3, backend="petsc", maxiter=2)
    assert all(r.converged and r.fallbacks == ["gmres+ilu"] for r in chained.records)
    assert chained.summary()["solver"]["fallbacks"] == {"gmres+ilu": 3}
    direct = _cavity_run(3, backend="petsc", method="gmres", preconditioner="ilu")
    assert _relative(chained.particles.v, direct.particles.v) < CAVITY_AGREE


def test_the_fallback_chain_runs_its_krylov_links_in_petsc() -> None:
    """The same chain for both backends: the requested PETSc solve (capped at 2
    iterations) fails, PETSc's GMRES + ILU solves; with that link capped too, the
    direct link (SuperLU here, scipy-only) does."""
    A, b = _system("nonsymmetric")
    x = spla.spsolve(A.tocsc(), b)
    res = DEFAULT_CHAIN.solve(A, b, maxiter=2, rtol=RTOL, backend="petsc")
    assert res.converged and res.fallbacks == ["gmres+ilu"]
    assert (res.method, res.preconditioner) == ("gmres", "ilu")
    assert "PETSc tfqmr" in res.message and _relative(res.x, x) < AGREE
    capped = FallbackChain((KrylovLink("gmres", "ilu", maxiter=1), DirectLink()))
    res = capped.solve(A, b, method="bicgstab", preconditioner="hypre", maxiter=2, rtol=RTOL,
                       backend="petsc")  # fmt: skip
    assert res.converged and res.fallbacks == ["gmres+ilu", "direct"] and res.method == "direct"
    assert _relative(res.x, x) < AGREE
    with pytest.raises(UnknownNameError, match="valid PETSc preconditioner names"):
        FallbackChain((KrylovLink("gmres", "ilu"),)).solve(A, b, preconditioner="gamg",
                                                           backend="petsc")  # fmt: skip


def test_stagnation_is_the_same_test_in_both_backends() -> None:
    """GMRES(1) on a skew-symmetric A never reduces the residual (r is orthogonal to A r):
    both backends stop after window + 1 iterations instead of running to maxiter."""
    n = 40
    A = sp.csr_array(sp.kron(sp.eye(n // 2), np.array([[0.0, 1.0], [-1.0, 0.0]])))
    b = np.ones(n)
    window = 10
    for backend in ("isph", "petsc"):
        with pytest.warns(ConvergenceWarning, match="stagnated after 11 iterations"):
            res = solve(A, b, method="gmres", preconditioner="none", restart=1,
                        stagnation=window, maxiter=1000, backend=backend)  # fmt: skip
        assert not res.converged and res.iterations == window + 1, backend
        assert res.residual_norm == pytest.approx(1.0)


def test_solve_poisson_falls_back_in_the_petsc_pipeline(two_ranks: dict) -> None:
    """The distributed pipeline with a fallback chain, on 1 and 2 ranks: the requested
    solve (maxiter 2) fails, PETSc's GMRES + ILU solves, as the scipy pipeline does;
    the direct link is skipped there (the rows are spread over the ranks)."""
    make, settings = mpi_solve.FALLBACK
    p = make()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        scipy = solve_poisson(**p.arguments(), **settings, rtol=RTOL, fallback=DEFAULT_CHAIN)
        petsc = solve_poisson(**p.arguments(), **settings, rtol=RTOL, backend="petsc",
                              fallback=DEFAULT_CHAIN)  # fmt: skip
    assert scipy.fallbacks == petsc.fallbacks == ["gmres+ilu"]
    assert petsc.converged and (petsc.method, petsc.preconditioner) == ("gmres", "ilu")
    _check_agreement(p, petsc.u, petsc.compatibility_defect, scipy)
    assert bool(two_ranks["fallback/converged"]) and str(two_ranks["fallback/links"]) == "gmres+ilu"
    assert _relative(two_ranks["fallback/u"], scipy.u) < AGREE
    capped = FallbackChain((KrylovLink("gmres", "ilu", maxiter=1), DirectLink()))
    with pytest.warns(ConvergenceWarning, match="fallback chain"):
        res = solve_poisson(**p.arguments(), **settings, backend="petsc", fallback=capped)
    assert not res.converged and res.fallbacks == ["gmres+ilu", "direct"]
    assert "direct skipped: the rows are spread over the MPI ranks" in res.message


@pytest.mark.parametrize("boundary", ["mixed", "neumann"])
def test_a_poisson_system_hands_its_assembled_matrix_to_petsc(boundary: str) -> None:
    """The one-piece system of a PoissonSystem, solved by PETSc (a floating problem
    through its pinned solves too), building no preconditioner of its own for PETSc,
    and the fallback chain taking over a capped solve: the scipy solution."""
    p = box_problem(2, 14, disorder="jittered", boundary=boundary)
    kw = p.arguments()
    settings = dict(method="gmres", preconditioner="ilu", rtol=RTOL)
    scipy = solve_poisson(**kw, laplacian="consistent", **settings)
    nl = find_neighbours(p.points, p.h, support=KERNELS.get("quartic").support)
    bc = parse_boundary(p.n, 2, kw["dirichlet"], kw["neumann"], None)
    volume = np.broadcast_to(p.volume, (p.n,)).astype(float)
    system = PoissonSystem(nl, volume=volume, bc=bc, laplacian="consistent")
    petsc = system.solve(p.f, options=SolverOptions(**settings, backend="petsc"))
    assert petsc.converged and _relative(petsc.u, scipy.u) < AGREE
    assert system.built == ()  # PETSc built its own
    capped = SolverOptions(**dict(settings, method="bicgstab"), maxiter=1, backend="petsc",
                           fallback=DEFAULT_CHAIN)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        chained = system.solve(p.f, options=capped)
    assert chained.converged and chained.fallbacks == ["gmres+ilu"]
    assert _relative(chained.u, scipy.u) < AGREE


def test_the_petsc_pipeline_follows_the_scipy_conventions() -> None:
    """rtol relative to the rows with unknowns (the Dirichlet values are not data),
    and a right-hand side of 2^700 solved by the exact power-of-two scaling."""
    p = box_problem(2, 14, disorder="jittered")
    kw = dict(laplacian="consistent", method="gmres", preconditioner="jacobi", rtol=RTOL)
    res = solve_poisson(**p.arguments(), **kw, backend="petsc")
    A = solve_poisson(**p.arguments(), **kw).matrix  # the same rows, assembled in one piece
    reference = np.linalg.norm(res.rhs[~res.dirichlet])
    assert res.residual_norm == pytest.approx(
        np.linalg.norm(res.rhs - A @ res.u) / reference, rel=1e-6
    )
    big = p.arguments()
    mask, g = big["dirichlet"]
    big.update(f=np.ldexp(big["f"], 700), dirichlet=(mask, np.ldexp(g, 700)))
    scaled = solve_poisson(**big, **kw, backend="petsc")
    assert scaled.converged and np.isfinite(scaled.residual_norm)
    assert _relative(np.ldexp(scaled.u, -700), res.u) < 1e-12


def test_bench_petsc_rows_solve_the_same_problem(capsys) -> None:
    """``isph bench petsc`` at a tiny size: one row per configuration and rank count,
    each converged to the baseline's discretisation error (no timing is asserted)."""
    import argparse

    from isph.apps.bench import petsc as bench_petsc

    parser = argparse.ArgumentParser()
    bench_petsc.add_arguments(parser)
    args = parser.parse_args(["--sizes", "2e3", "--ranks", "2", "--repeat", "1"])
    p = bench_petsc._problem(2e3)
    base = bench_petsc.measure(p, "isph", "qmr", "amg", args.rtol, 1)
    ours = bench_petsc.measure(p, "petsc", "bicgstab", "hypre", args.rtol, 1)
    assert ours["converged"] and ours["error"] == pytest.approx(base["error"], rel=1e-5)
    assert bench_petsc.run(args) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if not line.startswith("isph bench")]
    rows = [line.split() for line in lines if line.startswith(("isph ", "petsc "))]
    configs, probes = bench_petsc._pairs(args.configs), bench_petsc._pairs(args.probe)
    assert len(rows) == 1 + len(configs) + len(probes) + len(configs)
    assert [r[1] for r in rows].count("2") == len(configs)  # the mpiexec -n 2 rows
    assert "NOT converged" not in out and "failed" not in out
