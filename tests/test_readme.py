"""The README's examples run and do what they say: the Poisson example solves its
problem (harmonic u, Dirichlet box), the scene example lands its drop on the floor."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_poisson_example_matches_its_exact_solution() -> None:
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.S)
    assert block is not None, "README has no python example"
    namespace: dict = {}
    with contextlib.redirect_stdout(io.StringIO()) as out:
        exec(compile(block.group(1), "README.md", "exec"), namespace)
    res, exact = namespace["res"], namespace["exact"]
    assert res.converged and res.rtol < 1e-3
    # the consistent Laplacian at 41 x 41: second order, a few 1e-5 here
    assert np.abs(res.u - exact).max() < 2e-4
    assert out.getvalue().startswith("True")


def test_readme_scene_example_lands_its_drop_on_the_floor() -> None:
    """The shapes example: a disk of fluid falls 0.2 onto a solid floor (lands at
    t = sqrt(0.4 / g) = 0.2); at t = 0.3 it presses the floor down, more than its weight
    rho g A while it is still stopping (measured -17 N/m, the weight 7.7)."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    namespace: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(blocks[1], "README.md", "exec"), namespace)
    sim = namespace["sim"]
    assert sim.t == 0.3
    weight = sim.scene.rho0 * 9.81 * np.pi * 0.5**2
    assert sim.records[-1].forces["floor.pressure.y"] < -weight
    ps = sim.particles
    assert ps.x[ps.fluid, 1].min() > -0.5  # above the floor
