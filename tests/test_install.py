"""The installed package stands on its own: a plain (non-editable) install into a fresh
virtual environment runs ``isph study cavity --quick`` and ``isph bench step`` from a
folder outside the checkout, its scenes and reference tables coming from the package.

Nothing is downloaded: the project (its ``pyproject.toml``, ``README.md`` and
``isph/``, copied so that the build leaves the checkout clean) is built with the
test environment's setuptools (``--no-build-isolation``, ``--no-index``), and the
new environment sees the test environment's dependencies through a ``.pth`` file
that names their folders.  The folders' own ``.pth`` files are not run, so an
editable install of isph in the test environment (its import hook) stays invisible:
the test checks that the ``isph`` imported is the new environment's.  About a
minute, most of it numba compiling the fresh copy.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import shutil
import site
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
#: what the study's rows must show: measured 0.097-0.101 (quick: nx 12 and 16 to
#: t = 0.5); a cavity whose lid does not move scores 0.34 against Ghia
CAVITY_ERROR_BOUND = 0.2
BENCH_SCENES = ("cavity (eulerian)", "cavity (lagrangian)", "taylor-green", "dam break (3D)")


@dataclass(frozen=True)
class Installed:
    python: Path  # the new environment's interpreter
    isph: Path  # its console script
    purelib: Path  # its site-packages
    work: Path  # a working folder outside the checkout
    env: dict[str, str] = field(repr=False)  # the subprocesses' environment


def _clean_env() -> dict[str, str]:
    """The environment without what would put the checkout or other settings in front."""
    drop = {"PYTHONPATH", "PYTHONHOME", "PYTHONUSERBASE", "VIRTUAL_ENV", "PYTHONSTARTUP"}
    return {k: v for k, v in os.environ.items() if k not in drop and not k.startswith("PIP_")}


def _run(command: list, env: dict[str, str], cwd: Path, timeout: float = 600) -> str:
    proc = subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip
    assert proc.returncode == 0, f"{command} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def _dependency_dirs() -> list[str]:
    """The folders the test environment imports its dependencies from."""
    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    return [d for d in dict.fromkeys(dirs) if Path(d).is_dir()]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    missing = [m for m in ("pip", "setuptools", "wheel") if importlib.util.find_spec(m) is None]
    assert not missing, f"the install test builds with {missing} (pip install -e '.[dev]')"
    base = tmp_path_factory.mktemp("install")
    assert ROOT not in base.parents, "the install must run outside the checkout"
    env = _clean_env()
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.py[cod]", "*.nbi", "*.nbc")
    shutil.copytree(ROOT / "isph", src / "isph", ignore=ignore)
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], env, base)
    python = venv / ("Scripts" if os.name == "nt" else "bin") / "python"
    where = "import json, sysconfig; print(json.dumps(sysconfig.get_paths()))"
    paths = json.loads(_run([python, "-c", where], env, base))
    purelib = Path(paths["purelib"])
    (purelib / "isph_test_dependencies.pth").write_text("\n".join(_dependency_dirs()) + "\n")
    _run([python, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
          "--no-index", "--no-cache-dir", "--ignore-installed", "--disable-pip-version-check",
          src], env, base)  # fmt: skip
    work = base / "work"
    work.mkdir()
    return Installed(python, Path(paths["scripts"]) / "isph", purelib, work, env)


def test_the_new_environment_runs_the_installed_copy(installed: Installed) -> None:
    code = (
        "import importlib.util, isph, isph.apps.scenes.tables as t; "
        "print(isph.__file__); print(t.REFERENCE / 'ghia_re100.csv'); "
        "print(importlib.util.find_spec('lid_driven_cavity'))"
    )
    module, table, script = _run([installed.python, "-c", code], installed.env,
                                 installed.work).splitlines()  # fmt: skip
    assert Path(module).is_relative_to(installed.purelib)
    assert Path(table).is_relative_to(installed.purelib) and Path(table).is_file()
    assert script == "None"  # no case script on the path


def test_installed_study_cavity_quick(installed: Installed) -> None:
    out = installed.work / "study"
    stdout = _run([installed.isph, "study", "cavity", "--quick", "--quiet", "--out", out],
                  installed.env, installed.work)  # fmt: skip
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8, stdout  # 2 Laplacians x 2 presets x nx 12, 16
    assert all(r["status"] == "ok" for r in rows), [r["message"] for r in rows]
    errors = [float(r["error"]) for r in rows]
    assert all(0.0 < e < CAVITY_ERROR_BOUND for e in errors), errors
    assert (out / "results.md").is_file()


def test_installed_bench_step(installed: Installed) -> None:
    stdout = _run([installed.isph, "bench", "step", "--sizes", "10", "--steps", "1",
                   "--warmup", "1"], installed.env, installed.work)  # fmt: skip
    assert "failed" not in stdout, stdout
    rows = {line[:22].strip(): line[22:].split() for line in stdout.splitlines()}
    for name in BENCH_SCENES:
        nx, fluid, ms_per_step = rows[name][:3]
        assert nx == "10" and int(fluid) > 0 and float(ms_per_step) > 0, (name, stdout)
