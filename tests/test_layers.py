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


# --- no import cycles, inside a layer either ---------------------------------------


def _module_name(path: Path) -> str:
    return ".".join(_module(path) if path != ROOT / "__init__.py" else ["isph"])


def _module_imports(source: str, package: list[str], known: set[str]) -> set[str]:
    """The isph modules a source imports (deferred ones too; not those under
    ``if TYPE_CHECKING:``, which never run): ``from a.b import c`` is module a.b.c
    when there is one, else a.b."""
    tree = ast.parse(source)
    typing_only = {
        id(sub)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test)
        for stmt in node.body
        for sub in ast.walk(stmt)
    }
    out = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + (node.module.split(".") if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                name = f"{target}.{alias.name}"
                out.add(name if name in known else target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out & known


def _import_graph() -> dict[str, set[str]]:
    paths = [*MODULES, ROOT / "__init__.py"]
    known = {_module_name(p) for p in paths}
    graph = {}
    for p in paths:
        mod = _module(p) if p != ROOT / "__init__.py" else ["isph"]
        package = mod if p.name == "__init__.py" else mod[:-1]
        name = _module_name(p)
        graph[name] = _module_imports(p.read_text(), package, known) - {name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_itself_back():
    """No import cycle anywhere in the package, deferred imports included (registration
    by an import at the bottom of a module, a method importing its importer, two
    figure modules importing each other were the cycles found)."""
    assert _cycles(_import_graph()) == []


def test_the_cycle_finder_finds_a_deferred_cycle():
    known = {"isph.a", "isph.b"}
    graph = {"isph.a": _module_imports("def f():\n    from .b import g\n", ["isph"], known),
             "isph.b": _module_imports("from isph import a\n", ["isph"], known)}  # fmt: skip
    assert graph == {"isph.a": {"isph.b"}, "isph.b": {"isph.a"}}
    assert _cycles(graph) == [["isph.a", "isph.b"]]
    typed = _module_imports("if TYPE_CHECKING:\n    from .b import g\n", ["isph"], {"isph.b"})
    assert typed == set()
