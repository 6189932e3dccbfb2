"""Bad scenes, tried systematically (hypothesis): one field of a valid scene is made
bad; building the run must fail with an InputError naming that field, before any
output is written, and an existing output folder is left as it was."""

from __future__ import annotations

import argparse
import copy
import math

import numpy as np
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
    with pytest.raises(SystemExit) as refused:  # one line naming the setting, status 2
        run_case(scene, args)
    assert refused.value.code == 2
    after = sorted((p.relative_to(out), p.read_bytes()) for p in out.rglob("*") if p.is_file())
    assert after == before


# --- particle arrays ---------------------------------------------------------------------


def _particles():
    """The particles of the valid scene (rebuilt per example: the mutations write)."""
    scene = Scene.from_dict(valid())
    return scene, Simulation(scene).particles


@st.composite
def bad_particles(draw):
    """(scene, a particle set with one array made bad, the array the error must name)."""
    scene, ps = _particles()
    n, d = ps.n, ps.dim
    fluid = np.flatnonzero(ps.fluid)
    i = draw(st.sampled_from(fluid))
    kind = draw(st.sampled_from(
        ["non-finite", "non-positive", "rows", "dimension", "kind", "no fluid", "coincident",
         "inside a wall"]))  # fmt: skip
    if kind == "non-finite":
        name = draw(st.sampled_from(["x", "v", "p", "rho", "m", "normal"]))
        values = getattr(ps, name)
        values[(draw(st.integers(0, n - 1)),) + ((draw(st.integers(0, d - 1)),)
                                                 if values.ndim == 2 else ())] = draw(
            st.sampled_from([math.nan, math.inf, -math.inf]))  # fmt: skip
        return scene, ps, name
    if kind == "non-positive":
        name = draw(st.sampled_from(["rho", "m"]))
        getattr(ps, name)[draw(st.integers(0, n - 1))] = draw(st.sampled_from([0.0, -1.0]))
        return scene, ps, name
    if kind == "rows":
        name = draw(st.sampled_from(["v", "p", "rho", "m", "kind", "normal", "wall"]))
        setattr(ps, name, getattr(ps, name)[: n - draw(st.integers(1, 3))])
        return scene, ps, name
    if kind == "dimension":
        ps.x = np.c_[ps.x, np.zeros(n)]
        return scene, ps, "x"
    if kind == "kind":
        ps.kind[draw(st.integers(0, n - 1))] = draw(st.sampled_from([2, -1, 7]))
        return scene, ps, "kind"
    if kind == "no fluid":
        ps.kind[:] = 1
        return scene, ps, "kind"
    if kind == "coincident":  # onto another fluid particle or onto a wall particle
        ps.x[i] = ps.x[draw(st.sampled_from([j for j in range(n) if j != i]))]
        return scene, ps, "x"
    ps.x[i, 0] = -draw(st.floats(1e-9, 0.5))  # beyond the x- face at x = 0
    return scene, ps, "x"


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(bad_particles())
def test_a_bad_particle_array_is_refused_naming_it(case) -> None:
    scene, ps, name = case
    with pytest.raises(InputError) as err:
        Simulation(scene, particles=ps)
    assert f"particle array {name}" in str(err.value), str(err.value)


def test_a_corrupted_checkpoint_is_refused_and_the_run_folder_kept(tmp_path) -> None:
    """Resuming from a checkpoint whose positions hold a NaN: refused naming x and
    the particle, every file of the run as it was."""
    from isph.io import list_checkpoints, load_checkpoint, save_checkpoint

    scene = Scene.from_dict(valid())
    args = argparse.Namespace(out=str(tmp_path), quiet=True, case="box", checkpoint_every=0.05)
    run_case(scene, args)
    folder = tmp_path / "checkpoints"
    path = list_checkpoints(folder)[-1][1]
    arrays, meta = load_checkpoint(path)
    arrays["particles.x"][5, 1] = math.nan
    save_checkpoint(path, arrays, meta)
    before = sorted((p.relative_to(tmp_path), p.read_bytes()) for p in tmp_path.rglob("*")
                    if p.is_file())  # fmt: skip
    resumed = argparse.Namespace(out=str(tmp_path), quiet=True, case="box",
                                 resume=str(tmp_path))  # fmt: skip
    with pytest.raises(SystemExit, match=r"cannot resume: particle array x is not finite at "
                       "particle 5"):  # fmt: skip
        run_case(Scene.from_dict(valid()), resumed)
    after = sorted((p.relative_to(tmp_path), p.read_bytes()) for p in tmp_path.rglob("*")
                   if p.is_file())  # fmt: skip
    assert after == before
