"""The backend registry: names, options, and a clear error where a backend is not installed.

These run without PETSc; :mod:`tests.test_petsc` checks the petsc backend's solutions.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from isph.errors import BackendUnavailableError, InputError, UnknownNameError
from isph.flow.scene import FluidBlock, Scene, SolverSettings
from isph.poisson import BACKENDS, solve, solve_poisson
from isph.poisson.gallery import box_problem
from isph.poisson.preconditioners import PRECONDITIONERS
from isph.poisson.solvers import SOLVERS


def test_registry_lists_both_backends_and_their_names() -> None:
    assert BACKENDS.names() == ("isph", "petsc")
    scipy, petsc = BACKENDS.get("isph"), BACKENDS.get("petsc")
    assert BACKENDS.get("scipy") is scipy and "scipy" in BACKENDS  # its older name
    assert scipy.methods is SOLVERS and scipy.preconditioners is PRECONDITIONERS
    # the petsc backend knows every isph method and preconditioner, and BoomerAMG
    assert petsc.methods.names() == SOLVERS.names()
    assert petsc.preconditioners.names() == (*PRECONDITIONERS.names(), "hypre")
    assert scipy.prebuilt_preconditioners and not petsc.prebuilt_preconditioners
    with pytest.raises(UnknownNameError, match="unknown backend 'cuda'; valid backend names are: "
                       "isph, petsc"):  # fmt: skip
        solve(np.eye(2), np.ones(2), backend="cuda")


def test_scipy_backend_takes_no_petsc_options() -> None:
    with pytest.raises(InputError, match="options are PETSc options; backend='isph' takes none"):
        solve(np.eye(2), np.ones(2), options={"pc_type": "lu"})
    res = solve(np.diag([2.0, 4.0]), np.ones(2), options={})  # empty: nothing to refuse
    np.testing.assert_allclose(res.x, [0.5, 0.25])


def test_missing_petsc_is_a_clear_error_before_any_work(monkeypatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "petsc4py" else real(name, *a)
    )
    p = box_problem(2, 6)
    message = r"backend='petsc' cannot run here: petsc4py is not installed; pip install"
    with pytest.raises(BackendUnavailableError, match=message):
        solve(np.eye(2), np.ones(2), backend="petsc")
    with pytest.raises(BackendUnavailableError, match=message):
        solve_poisson(**p.arguments(), backend="petsc")
    scene = Scene("s", 2, 0.1, ((0, 0), (1, 1)), [FluidBlock((0, 0), (1, 1))],
                  solver=SolverSettings(backend="petsc"))  # fmt: skip
    with pytest.raises(BackendUnavailableError, match=message):
        scene.check()
    # the scipy backend is untouched
    res = solve_poisson(**p.arguments())
    assert res.converged and p.error(res.u) < 0.05


def test_a_backend_gets_the_settings_as_one_checked_options_object(monkeypatch) -> None:
    """solve() hands the backend one SolverOptions (the tolerance resolved, b scaled,
    restart and the PETSc options in it) and a prebuilt preconditioner beside it; the
    isph backend then solves as it was asked (GMRES's restart length reaches it)."""
    import dataclasses

    import scipy.sparse as sp

    from isph.poisson import SolverOptions
    from isph.poisson.fallback import DEFAULT_CHAIN

    T = sp.diags_array([-np.ones(19), 2.0 * np.ones(20), -np.ones(19)], offsets=[-1, 0, 1])
    A = sp.csr_array(sp.kron(T, sp.eye(20)) + sp.kron(sp.eye(20), T))  # a 20 x 20 Laplacian
    b = np.random.default_rng(0).standard_normal(A.shape[0])
    isph = BACKENDS.get("isph")
    seen = []

    def spy(A, b, settings, **kwargs):
        seen.append((settings, kwargs.get("prebuilt")))
        return isph.solve(A, b, settings, **kwargs)

    monkeypatch.setitem(BACKENDS._items, "isph", dataclasses.replace(isph, solve=spy))
    short = solve(A, b, method="gmres", preconditioner="none", rtol=1e-10, restart=2)
    full = solve(A, b, method="gmres", preconditioner="none", rtol=1e-10, restart=200)
    (s2, pre2), (s200, _) = seen
    assert isinstance(s2, SolverOptions) and (s2.method, s2.rtol, s2.restart) == ("gmres", 1e-10, 2)
    assert pre2 is None and s2.preconditioner == "none" and s200.restart == 200
    assert short.converged and full.converged and short.iterations > full.iterations
    M = PRECONDITIONERS.get("jacobi")(A)
    solve(A, b, preconditioner=M, rtol=1e-8)
    assert seen[-1][1] is M
    with pytest.raises(InputError, match="stagnation is set by the fallback chain"):
        SolverOptions(stagnation=5, fallback=DEFAULT_CHAIN).check()
