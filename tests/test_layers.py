"""The package's layers (README, "Layout"): a module imports only its own layer and
the layers before it, deferred imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import isph

ROOT = Path(isph.__file__).parent

#: the layers in data-flow order: top-level modules or subpackages of isph
LAYERS = [
    {"errors", "registry", "config", "arguments"},
    {"kernels", "particles", "geometry", "shapes", "neighbours", "operators"},
    {"poisson"},
    {"io"},
    {"flow"},
    {"apps"},
]


def _layer(top: str) -> int:
    for k, names in enumerate(LAYERS):
        if top in names:
            return k
    raise AssertionError(f"isph.{top} is in no layer: add it to LAYERS and the README")


def _module(path: Path) -> list[str]:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level isph name) of every isph import in the file."""
    mod = _module(path)
    return _parse(path.read_text(), mod if path.name == "__init__.py" else mod[:-1])


def _parse(source: str, package: list[str]) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = base + (node.module.split(".") if node.module else [])
                if len(target) == 1:  # "from .. import x" at the top of the package
                    target += [node.names[0].name]
            else:
                target = (node.module or "").split(".")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("isph."):
                    out.append((node.lineno, a.name.split(".")[1]))
            continue
        else:
            continue
        if target[0] == "isph" and len(target) > 1:
            out.append((node.lineno, target[1]))
    return out


MODULES = sorted(p for p in ROOT.rglob("*.py") if p != ROOT / "__init__.py")


def test_every_module_is_in_a_layer():
    tops = {_module(p)[1] for p in MODULES}
    for top in tops:
        _layer(top)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_respect_the_layers(path: Path):
    own = _layer(_module(path)[1])
    above = [f"line {line}: isph.{top}" for line, top in _imports(path) if _layer(top) > own]
    assert not above, f"{path.relative_to(ROOT)} imports a later layer: {above}"


def test_the_parser_resolves_relative_and_deferred_imports():
    """A violation in each import form is seen (else the test above proves nothing)."""
    source = (
        "from ...apps.case import run_case\n"
        "from .. import flow\n"
        "def f():\n"
        "    import isph.io.vtu\n"
        "    from isph.kernels import get_kernel\n"
        "    from .krylov import qmr\n"
    )
    found = [top for _, top in _parse(source, ["isph", "poisson", "sub"])]
    assert sorted(found) == ["apps", "io", "kernels", "poisson", "poisson"]
