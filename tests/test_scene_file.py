"""Scenes written as JSON or TOML files and run with ``isph run FILE`` (isph.apps.scene_file):
the file's scene is the Python one, its run is the Python run, bad files are refused
naming the file."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from test_solids import sloped_tank

from isph.apps.cli import main as cli
from isph.apps.scene_file import load_scene
from isph.errors import InputError
from isph.flow.simulation import Simulation
from isph.io.checkpoint import latest_checkpoint, load_checkpoint

TOML = """
name = "drop"
dim = 2
dx = 0.1
domain = [[-1.5, -1.5], [1.5, 1.5]]
fluid = [{shape = "sphere", centre = [0.0, 0.5], radius = 0.5}]
solids = [{shape = {shape = "box", lo = [-1.5, -1.5], hi = [1.5, -0.5]}, name = "floor"}]

[effects.free_surface]
[effects.gravity]
g = [0.0, -9.81]

[time]
t_end = 0.1
"""


def test_a_json_scene_file_runs_as_the_python_scene(tmp_path, capsys):
    scene = sloped_tank(10, obstacle=True)
    scene.time.t_end = 0.05
    path = tmp_path / "tank.json"
    path.write_text(json.dumps(scene.to_dict()))
    assert load_scene(path).to_dict() == scene.to_dict()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        assert cli(["run", str(path), "--out", str(tmp_path / "run"), "--quiet",
                    "--output-every", "0"]) == 0  # fmt: skip
        sim = Simulation(scene)
    sim.run()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == sim.steps
    arrays, _ = load_checkpoint(latest_checkpoint(tmp_path / "run" / "checkpoints"))
    assert np.array_equal(arrays["particles.x"], sim.particles.x)
    assert "obstacle.pressure.y" in (tmp_path / "run" / "forces.csv").read_text().splitlines()[0]


def test_a_toml_scene_file_is_the_same_scene_as_its_json(tmp_path):
    path = tmp_path / "drop.toml"
    path.write_text(TOML)
    scene = load_scene(path)
    assert scene.solids[0].name == "floor" and scene.fluid[0].kind == "sphere"
    again = tmp_path / "drop.json"
    again.write_text(json.dumps(scene.to_dict()))
    assert load_scene(again).to_dict() == scene.to_dict()


def test_bad_scene_files_are_refused_naming_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    data = {"name": "x", "dim": 2, "dx": 0.1, "domain": [[0, 0], [1, 1]],
            "fluid": [{"lo": [0, 0], "hi": [1, 1]}], "colour": "red"}  # fmt: skip
    bad.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"scene file '.*bad.json': scene: unknown key 'colour'"):
        load_scene(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("dim = ")
    with pytest.raises(InputError, match="cannot be read"):
        load_scene(broken)
    with pytest.raises(InputError, match=r"the suffix must be one of \.json, \.toml"):
        load_scene(tmp_path / "scene.yaml")
    good = tmp_path / "drop.toml"
    good.write_text(TOML)
    with pytest.raises(SystemExit):
        cli(["run", str(good), "--nx", "20"])


def test_the_walkthroughs_toml_is_a_scene(tmp_path):
    """docs/scenes.md's TOML example loads and is the scene its Python steps build."""
    import re
    from pathlib import Path

    import isph

    page = (Path(__file__).resolve().parents[1] / "docs" / "scenes.md").read_text()
    toml = re.search(r"```toml\n(.*?)```", page, re.S).group(1)
    path = tmp_path / "tank.toml"
    path.write_text(toml)
    scene = load_scene(path)
    assert [s.name for s in scene.solids] == ["slope", "obstacle"]
    built = isph.Scene(
        name="tank", dim=2, dx=0.02, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[isph.FluidBlock((0.0, 0.0), (1.0, 0.5))], walls=("x-", "x+", "y-"),
        effects={"gravity": {"g": (0.0, -9.81)}, "free_surface": {}}, rho0=1000.0,
        solids=[isph.Solid(isph.HalfPlane((0.0, 0.05), (-1.0, 5.0)), name="slope"),
                isph.Solid(isph.Box((0.15, 0.2), (0.35, 0.3)), name="obstacle")],
        time=isph.TimeSettings(t_end=1.0),
    )  # fmt: skip
    assert scene.to_dict() == built.check().to_dict()
