"""Scenes written as files: ``isph run my_scene.json`` (or ``.toml``) runs them.

A scene file holds what :meth:`isph.flow.scene.Scene.to_dict` writes (``Scene.from_dict``
reads it, unknown keys are errors that list the valid ones): name, dim, dx, domain,
fluid (shapes: ``{"shape": "sphere", "centre": [...], "radius": r}``, or a box as
``{"lo": [...], "hi": [...]}``), walls, solids (``{"shape": {...}, "name": ...}``),
effects, time, solver, projection, output.  Callables (initial velocity, pressure or
position, motions given as functions) cannot be written in a file: a scene that
needs them is a Python case script.  The run takes every common case option
(:func:`isph.apps.case.case_arguments`) except ``--nx`` (the file sets dx), and writes
frames, checkpoints, figures and ``summary.json`` as a case script does.

Example (TOML)::

    name = "drop"
    dim = 2
    dx = 0.05
    domain = [[-1.5, -1.5], [1.5, 1.5]]
    fluid = [{shape = "sphere", centre = [0.0, 0.0], radius = 1.0}]
    [effects.free_surface]
    [effects.gravity]
    g = [0.0, -9.81]
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..flow.scene import Scene
from .case import case_arguments, run_case
from .figures import run_figures

__all__ = ["SCENE_SUFFIXES", "load_scene", "run_scene_file"]

#: file suffix -> reader of its text
SCENE_SUFFIXES = {".json": json.loads, ".toml": tomllib.loads}


def load_scene(path: str | Path) -> Scene:
    """The checked scene a JSON or TOML scene file describes; errors name the file."""
    path = Path(path)
    reader = SCENE_SUFFIXES.get(path.suffix.lower())
    if reader is None:
        raise InputError(f"scene file {str(path)!r}: the suffix must be one of "
                         f"{', '.join(SCENE_SUFFIXES)}")  # fmt: skip
    try:
        data = reader(path.read_text())
    except (OSError, ValueError) as exc:  # JSONDecodeError and TOMLDecodeError are ValueErrors
        raise InputError(f"scene file {str(path)!r} cannot be read: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(f"scene file {str(path)!r} must hold a mapping (the scene's fields)")
    data.setdefault("name", path.stem)
    try:
        return Scene.from_dict(data)
    except InputError as exc:
        raise InputError(f"scene file {str(path)!r}: {exc}") from None


def run_scene_file(path: str | Path, argv: Sequence[str] = ()) -> dict[str, Any]:
    """Run the scene of `path` with the case options `argv`; its summary."""
    scene = load_scene(path)
    parser = case_arguments(f"the scene of {path}", {"case": scene.name})
    args = parser.parse_args(list(argv))
    if args.nx is not None:
        parser.error("--nx does not apply to a scene file (its dx sets the resolution)")
    return run_case(scene, args, figures=lambda sim, out: run_figures(out, records=sim.records))
