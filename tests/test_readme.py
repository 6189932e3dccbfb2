"""The README's Poisson example runs and solves its problem (harmonic u, Dirichlet box)."""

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
