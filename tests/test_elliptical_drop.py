"""The elliptical drop (Monaghan 1994): the exact drop against the momentum equation,
a run against the exact drop, and scenes whose fluid is a shape."""

from __future__ import annotations

import numpy as np
import pytest

from isph.apps.scenes import elliptical_drop as ed
from isph.errors import InputError
from isph.flow.build import fluid_points
from isph.flow.scene import FluidBlock, Scene
from isph.flow.simulation import Simulation
from isph.shapes import Box, Sphere


def test_the_exact_drop_solves_the_momentum_equation() -> None:
    """u = A (-x, y), p = P (1 - x^2/a^2 - y^2/b^2): Du/Dt = -grad p / rho at points
    inside the drop (time derivatives by central differences), the surface moves with
    the fluid (da/dt = -A a), the volume and the kinetic energy stay."""
    t, eps = np.array([0.001, 0.004, 0.007]), 1e-7
    ref, plus, minus = ed.exact(t), ed.exact(t + eps), ed.exact(t - eps)
    dA = (plus["A"] - minus["A"]) / (2 * eps)
    da = (plus["a"] - minus["a"]) / (2 * eps)
    A, a, b, P = ref["A"], ref["a"], ref["b"], ref["P"]
    for x, y in [(0.1, 0.3), (-0.2, 0.5), (0.3, -0.9)]:
        du = -dA * x + A**2 * x  # Du/Dt = du/dt + u du/dx for u = -A x
        dv = dA * y + A**2 * y
        assert np.allclose(du, 2 * P * x / (ed.RHO * a**2), rtol=1e-6)
        assert np.allclose(dv, 2 * P * y / (ed.RHO * b**2), rtol=1e-6)
    assert np.allclose(da, -A * a, rtol=1e-6)
    assert np.allclose(a * b, 1.0)
    ke = A**2 * (a**2 + b**2)
    assert np.allclose(ke, ed.A0**2 * 2, rtol=1e-9)
    assert ed.exact(ed.T_END)["b"][0] == pytest.approx(1.94, abs=0.01)  # at 0.0076 s


def test_the_drop_at_nx_20_follows_the_exact_ellipse() -> None:
    """Measured: the semi-axis b at 0.0076 s -0.43 % (nx 20), -0.13 % (40), -0.05 %
    (80); the largest semi-axis error over the run 0.85 / 0.91 / 0.41 %; the kinetic
    energy within 1.6 / 0.7 / 0.3 % of its start (lost: nothing may add it)."""
    sim = Simulation(ed.make_scene(20))
    log = ed.DropLog()
    sim.observers.append(log)
    while sim.t < ed.T_END * (1 - 1e-9):
        sim.step()
    res = ed.validate(sim, log)
    assert res["t"] == pytest.approx(ed.T_END)
    assert abs(res["b_error"]) < 0.01
    assert res["axes_error"] < 0.015
    assert res["kinetic_change"] < 0.025
    assert max(log.kinetic[1:]) <= log.kinetic[0] * (1 + 1e-6)  # never gains energy


def _scene(fluid, **kw) -> Scene:
    base = dict(name="shapes", dim=2, dx=0.1, domain=((0.0, 0.0), (2.0, 2.0)), fluid=fluid,
                effects={"free_surface": {}})  # fmt: skip
    return Scene(**{**base, **kw}).check()


def test_a_fluid_shape_fills_the_domain_lattice() -> None:
    disk = Sphere((1.0, 1.0), 0.55)
    x = fluid_points(_scene([disk]))
    grid = (np.stack(np.meshgrid(*[np.arange(20) + 0.5] * 2, indexing="ij"), -1)
            .reshape(-1, 2) * 0.1)  # fmt: skip
    expected = grid[np.linalg.norm(grid - 1.0, axis=1) < 0.55]
    assert np.allclose(np.sort(x, axis=0), np.sort(expected, axis=0))
    # a box keeps its own lattice (every existing scene's particles), overlaps once
    both = fluid_points(_scene([FluidBlock((0.0, 0.0), (1.0, 1.0)), disk]))
    assert np.unique(np.rint(both / 0.01), axis=0).shape[0] == both.shape[0]
    assert both.shape[0] == 100 + expected.shape[0] - (expected < 1.0).all(axis=1).sum()
    assert FluidBlock is Box


def test_shapes_in_plain_data_round_trip_and_old_scenes_still_read() -> None:
    scene = _scene([Sphere((1.0, 1.0), 0.5) - Box((0.9, 0.0), (1.1, 2.0))])
    again = Scene.from_dict(scene.to_dict())
    assert again.fluid == scene.fluid
    old = {**scene.to_dict(), "fluid": [{"lo": [0.0, 0.0], "hi": [1.0, 1.0]}]}
    assert Scene.from_dict(old).fluid == [Box((0.0, 0.0), (1.0, 1.0))]


def test_bad_fluid_shapes_are_refused() -> None:
    with pytest.raises(InputError, match=r"scene.fluid\[0\] must be a 2D shape"):
        _scene([Sphere((1.0, 1.0, 1.0), 0.5)])
    with pytest.raises(InputError, match=r"scene.fluid\[0\] lies outside scene.domain"):
        _scene([Sphere((5.0, 5.0), 0.5)])
    with pytest.raises(InputError, match=r"scene.fluid\[0\]: unknown shape 'blob'"):
        Scene.from_dict({**_scene([Sphere((1.0, 1.0), 0.5)]).to_dict(),
                         "fluid": [{"shape": "blob"}]})  # fmt: skip
    with pytest.raises(InputError, match=r"scene.fluid\[0\] holds no lattice point"):
        fluid_points(_scene([Sphere((1.0, 1.0), 0.01)]))
