"""What several test modules share: the repository's case scripts, run as ``python
cases/NAME.py`` runs them.

The tests import the scenes from the package (:mod:`isph.apps.scenes`); only the
smoke tests of the scripts themselves (``test_cases.py``) run a script, through
the :func:`run_case_script` fixture.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from isph.apps.cli import run_script

#: the runnable case scripts of the checkout
CASES = Path(__file__).resolve().parents[1] / "cases"


@pytest.fixture
def run_case_script(tmp_path: Path) -> Callable[..., dict[str, Any]]:
    """``run(name, *options) -> summary``: run ``cases/<name>.py`` with the options
    (as ``isph run`` does, in this process), its output in a temporary folder, and
    return its ``summary.json`` (with ``"out"``: the folder)."""

    def run(name: str, *options: str) -> dict[str, Any]:
        out = tmp_path / name
        run_script(str(CASES / f"{name}.py"), [*options, "--out", str(out), "--quiet"])
        return {**json.loads((out / "summary.json").read_text()), "out": out}

    return run
