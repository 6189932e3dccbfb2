"""Bad scenes, tried systematically (hypothesis): one field of a valid scene is made
bad; building the run must fail with an InputError naming that field, before any
output is written, and an existing output folder is left as it was."""

from __future__ import annotations

import argparse
import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from isph.apps.case import run_case
from isph.errors import InputError
from isph.flow.scene import Scene
from isph.flow.simulation import Simulation


def valid() -> dict:
    return {
        "name": "box", "dim": 2, "dx": 0.125, "domain": [[0, 0], [1, 1]],
        "fluid": [{"lo": [0, 0], "hi": [1, 0.5]}], "walls": ["x-", "x+", "y-"],
        "effects": {"viscosity": {"nu": 0.01}, "gravity": {"g": [0, -9.81]},
                    "free_surface": {}},
        "time": {"t_end": 0.1},
    }  # fmt: skip


BAD_NUMBERS = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e-300])
#: an unbounded end time is allowed (a run is then stopped by its caller)
BAD_END = st.sampled_from([math.nan, -math.inf, 0.0, -1.0, -1e-300])


def _set(path: tuple, value):
    def change(d: dict) -> dict:
        d = copy.deepcopy(d)
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        return d

    return change


#: (what the message must name, strategy of changes to the valid scene)
MUTATIONS = [
    ("dx", BAD_NUMBERS.map(lambda v: _set(("dx",), v))),
    ("dx", st.floats(min_value=1.01, max_value=1e6).map(lambda v: _set(("dx",), v))),
    ("dim", st.sampled_from([0, 1, 4, 2.5]).map(lambda v: _set(("dim",), v))),
    ("domain", st.sampled_from([math.nan, math.inf]).map(lambda v: _set(("domain", 1, 0), v))),
    ("domain", st.just(_set(("domain",), [[0, 0, 0], [1, 1, 1]]))),
    ("fluid", st.floats(0.0, 0.5).map(
        lambda v: _set(("fluid", 0), {"lo": [v, 0], "hi": [v, 0.5]}))),
    ("fluid", st.floats(1.01, 10).map(lambda v: _set(("fluid", 0, "hi"), [v, 0.5]))),
    ("fluid", st.just(_set(("fluid", 0, "lo"), [0, 0, 0]))),
    ("fluid", st.just(_set(("fluid",), []))),
    ("walls", st.sampled_from(["w+", "z-", "x", ""]).map(lambda v: _set(("walls",), ["x-", v]))),
    ("nu", BAD_NUMBERS.map(lambda v: _set(("effects", "viscosity", "nu"), v))),
    ("g", st.sampled_from([[0, 0, -9.81], [math.nan, 0], "down"]).map(
        lambda v: _set(("effects", "gravity", "g"), v))),
    ("viscosty", st.just(_set(("effects", "viscosty"), {"nu": 0.01}))),
    ("mu", st.just(_set(("effects", "viscosity", "mu"), 1.0))),
    ("t_end", BAD_END.map(lambda v: _set(("time", "t_end"), v))),
    ("cfl", st.sampled_from([math.nan, 0.0, -0.1, 0.51, 2.0]).map(
        lambda v: _set(("time", "cfl"), v))),
]  # fmt: skip


@st.composite
def bad_scene(draw) -> tuple[str, dict]:
    field, strategy = draw(st.sampled_from(MUTATIONS))
    return field, draw(strategy)(valid())


def test_the_valid_scene_builds() -> None:
    assert Simulation(Scene.from_dict(valid())).particles.n > 0


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bad_scene())
def test_a_bad_field_is_refused_naming_it(case: tuple[str, dict]) -> None:
    field, data = case
    with pytest.raises(InputError) as err:
        Simulation(Scene.from_dict(data))
    assert field in str(err.value), str(err.value)


def _spoil(scene: Scene, field: str, value) -> Scene:
    """`scene` with one attribute made bad after construction (no check runs yet)."""
    owner = scene.time if field in ("t_end", "cfl") else scene
    setattr(owner, field, value)
    return scene


SPOILS = st.one_of(
    st.tuples(st.just("dx"), BAD_NUMBERS),
    st.tuples(st.just("t_end"), BAD_END),
    st.tuples(st.just("cfl"), st.sampled_from([math.nan, 0.0, 0.6, 5.0])),
    st.tuples(st.just("walls"), st.just(("x-", "w+"))),
    st.tuples(st.just("effects"), st.just({"viscosty": {"nu": 0.01}})),
    st.tuples(st.just("fluid"), st.just([])),
)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(SPOILS)
def test_a_bad_scene_leaves_the_output_folder_alone(tmp_path_factory, spoil) -> None:
    out = tmp_path_factory.mktemp("run")
    (out / "summary.json").write_text('{"earlier": "run"}')
    (out / "frames").mkdir()
    (out / "frames" / "particles_000000.vtu").write_text("an earlier frame")
    before = sorted((p.relative_to(out), p.read_bytes()) for p in out.rglob("*") if p.is_file())
    scene = _spoil(Scene.from_dict(valid()), *spoil)
    args = argparse.Namespace(out=str(out), quiet=True, case="box")
    with pytest.raises(InputError):
        run_case(scene, args)
    after = sorted((p.relative_to(out), p.read_bytes()) for p in out.rglob("*") if p.is_file())
    assert after == before
