"""rtol = "auto" where it is accepted: solve_poisson, solve, the scene and the case option."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse as sp
from tiny_scenes import taylor_green

from isph.apps.case import apply_arguments, case_arguments
from isph.errors import InputError
from isph.flow.projection.step import _neighbours
from isph.flow.simulation import Simulation
from isph.poisson import solve, solve_poisson
from isph.poisson.tolerance import (
    RTOL_CEILING,
    RTOL_FLOOR,
    auto_rtol,
    discretisation_error,
    rtol_for_error,
    step_rtol,
)


def _dirichlet_box(n: int = 25):
    g = np.linspace(0.0, 1.0, n)
    x = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    x[:, :] += np.where((x > 0) & (x < 1), 0.15 / (n - 1), 0.0) * np.sin(37 * x[:, ::-1])
    u = np.sin(np.pi * x[:, 0]) * np.sinh(np.pi * x[:, 1]) / np.sinh(np.pi) + x[:, 0] ** 2
    f = np.full(x.shape[0], 2.0)
    edge = (x.min(axis=1) <= 0) | (x.max(axis=1) >= 1)
    spacing = 1.0 / (n - 1)
    return x, u, dict(f=f, volume=spacing**2, h=1.3 * spacing, dirichlet=(edge, u),
                      laplacian="consistent")  # fmt: skip


def test_solve_poisson_auto_takes_the_rule_and_keeps_the_error():
    x, u, kw = _dirichlet_box()
    tight = solve_poisson(x, **kw, rtol=1e-10)
    auto = solve_poisson(x, **kw, rtol="auto")
    assert auto.rtol == pytest.approx(auto_rtol(x, **kw).rtol)
    assert 1e-10 < auto.rtol <= RTOL_CEILING
    assert auto.converged and auto.iterations < tight.iterations
    # the relative L2 error the rule is made for: the algebraic part adds in quadrature
    e_tight, e_auto = (float(np.linalg.norm(r.u - u) / np.linalg.norm(u)) for r in (tight, auto))
    assert e_auto <= 1.05 * e_tight


def test_solve_auto_needs_the_estimated_error():
    A = sp.diags(np.linspace(1.0, 2.0, 50)).tocsr()
    b = np.ones(50)
    res = solve(A, b, rtol="auto", error=1e-3)
    assert res.rtol == pytest.approx(rtol_for_error(1e-3, 50)) == 1e-3 / math.sqrt(50)
    assert res.converged and np.linalg.norm(A @ res.x - b) <= res.rtol * np.linalg.norm(b)
    with pytest.raises(InputError, match="error="):
        solve(A, b, rtol="auto")
    with pytest.raises(InputError, match="error"):
        solve(A, b, rtol="auto", error=-1.0)
    with pytest.raises(InputError, match="rtol"):
        solve(A, b, rtol="fast")
    with pytest.raises(InputError, match="rtol"):
        solve_poisson(*_dirichlet_box()[:1], **_dirichlet_box()[2], rtol="fast")


def test_the_scene_accepts_auto_and_refuses_other_words():
    scene = taylor_green()
    dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, rtol="auto")).check()
    for bad in ("fast", 0.0, 1.0, True):
        bad_scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, rtol=bad))
        with pytest.raises(InputError, match=r"scene\.solver\.rtol"):
            bad_scene.check()


def test_step_auto_rtol_follows_the_pressure_and_survives_a_restart():
    scene = taylor_green(t_end=1.0)
    scene = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, rtol="auto",
                                                                  reuse_steps=3))  # fmt: skip
    sim = Simulation(scene)
    first = sim.step()
    # p = 0 before the first step: the length is the cap L / pi, the tightest tolerance
    n = int(sim.particles.fluid.sum())
    radius = 2.0 * scene.h  # the quartic kernel's support
    cap = rtol_for_error(discretisation_error("consistent", radius, 1.0 / math.pi), n)
    assert first.rtol == pytest.approx(cap)
    for _ in range(3):
        rec = sim.step()
    # re-estimated from the Taylor-Green pressure, which varies over 1 / (4 pi) (p ~ cos 4 pi x)
    nl = _neighbours(sim.particles, scene, np.array([True, True]))
    fluid = np.flatnonzero(sim.particles.fluid)
    assert rec.rtol > 3 * cap
    assert RTOL_FLOOR <= rec.rtol <= RTOL_CEILING
    arrays, meta = sim.state()
    again = Simulation.from_state(scene, arrays, meta)
    a, b = sim.step(), again.step()
    assert a.rtol == b.rtol
    np.testing.assert_array_equal(sim.particles.v, again.particles.v)
    expected = step_rtol(nl, sim.particles.p, fluid, h=scene.h, kernel=scene.kernel, extent=1.0)
    assert expected > 3 * cap


def test_case_option_rtol_auto():
    p = case_arguments("test", {"nx": 8})
    args = p.parse_args(["--rtol", "auto"])
    assert args.rtol == "auto"
    assert apply_arguments(taylor_green(), args).solver.rtol == "auto"
    assert p.parse_args(["--rtol", "1e-6"]).rtol == 1e-6
    with pytest.raises(SystemExit):
        p.parse_args(["--rtol", "fast"])
