"""The public front door: ``import isph`` and the names it exports."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import isph


@pytest.mark.parametrize("name", isph.__all__)
def test_every_exported_name_is_the_defining_modules_object(name: str) -> None:
    if name == "__version__":
        assert isph.__version__.split(".")[0].isdigit()
        return
    module = importlib.import_module(isph._EXPORTS[name])
    assert getattr(isph, name) is getattr(module, name)


def test_exports_cover_the_front_door_and_the_registries() -> None:
    from isph.registry import Registry

    assert {"solve_poisson", "PoissonResult", "Scene", "Simulation", "run_case"} <= set(
        isph.__all__
    )
    registries = [n for n in isph.__all__ if isinstance(getattr(isph, n, None), Registry)]
    assert set(registries) == {"KERNELS", "LAPLACIANS", "SOLVERS", "PRECONDITIONERS", "BACKENDS",
                               "PHYSICS", "PAIR_WEIGHTS", "SHAPES"}  # fmt: skip
    # what a scene is written with (issue: FluidBlock, TimeSettings, ParticleSet were missing)
    assert {"FluidBlock", "TimeSettings", "ParticleSet", "Sphere", "Polygon",
            "TriangleMesh"} <= set(isph.__all__)  # fmt: skip
    assert "qmr" in isph.SOLVERS and "quartic" in isph.KERNELS
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        isph.nonsense  # noqa: B018


def test_import_isph_imports_no_submodule() -> None:
    code = "import sys, isph; print(sorted(m for m in sys.modules if m.startswith('isph.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
