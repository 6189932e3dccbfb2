"""Scene validation: unknown keys and effects fail with the valid names;
bad values name the field."""

from __future__ import annotations

import math

import pytest

from isph.errors import InputError, UnknownNameError
from isph.flow.physics import PHYSICS
from isph.flow.scene import FluidBlock, Scene, TimeSettings


def base(**kw) -> dict:
    d = {
        "name": "box",
        "dim": 2,
        "dx": 0.1,
        "domain": [[0, 0], [1, 1]],
        "fluid": [{"lo": [0, 0], "hi": [1, 1]}],
        "walls": ["x-", "x+", "y-", "y+"],
        "effects": {"viscosity": {"nu": 0.01}},
    }
    d.update(kw)
    return d


def test_from_dict_round_trip() -> None:
    s = Scene.from_dict(base())
    assert (
        s.dim == 2
        and s.walls == ("x-", "x+", "y-", "y+")
        and s.effects == {"viscosity": {"nu": 0.01}}
    )
    again = Scene.from_dict(
        {k: v for k, v in s.to_dict().items() if k not in ("initial_velocity", "initial_pressure")}
    )
    assert again.to_dict() == s.to_dict()


def test_unknown_key_lists_valid_keys() -> None:
    with pytest.raises(InputError, match=r"unknown key 'viscosty'.*valid keys are: name, dim, dx"):
        Scene.from_dict(base(viscosty=1))
    with pytest.raises(InputError, match=r"scene.time: unknown key 'tend'.*t_end"):
        Scene.from_dict(base(time={"tend": 1.0}))


def test_unknown_effect_lists_valid_effects() -> None:
    with pytest.raises(UnknownNameError) as err:
        Scene.from_dict(base(effects={"gravitation": {"g": [0, -1]}}))
    for name in PHYSICS.names():
        assert name in str(err.value)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"effects": {"viscosity": {"nu": -1.0}}}, "nu"),
        ({"effects": {"viscosity": {}}}, "nu"),
        ({"effects": {"viscosity": {"nu": 0.1, "mu": 1}}}, "mu"),
        ({"effects": {"gravity": {"g": [0, 0, -9.81]}}}, "g"),
        ({"time": {"cfl": 0.0}}, "cfl"),
        ({"time": {"cfl": 0.6}}, "cfl"),
        ({"time": {"t_end": -1.0}}, "t_end"),
        ({"time": {"dt_max": 0.0}}, "dt_max"),
        ({"dx": 2.0}, "dx"),
        ({"dx": -0.1}, "dx"),
        ({"dim": 4}, "dim"),
        ({"walls": ["x-", "w+"]}, "walls"),
        ({"fluid": [{"lo": [0, 0], "hi": [2, 1]}]}, "fluid"),
        ({"solver": {"rtol": 2.0}}, "rtol"),
        ({"solver": {"projection": "exact"}}, "projection"),
        ({"effects": {"periodic": {"axes": ["z"]}}}, "axes"),
        ({"effects": {"moving_walls": {"velocity": {"z+": [1, 0]}}}}, "velocity"),
        ({"effects": {"shifting": {"kind": "magic"}}}, "kind"),
    ],
)
def test_out_of_range_values_name_the_field(change: dict, field: str) -> None:
    with pytest.raises(InputError, match=field):
        Scene.from_dict(base(**change))


def test_unknown_solver_names_list_valid_ones() -> None:
    with pytest.raises(UnknownNameError, match="qmr"):
        Scene.from_dict(base(solver={"method": "sor"}))
    with pytest.raises(UnknownNameError, match="bonet0"):
        Scene.from_dict(base(projection={"weights": "fancy"}))


def test_solver_backend_and_fallback_chain_are_validated() -> None:
    """The backend and the chain's links are checked against the backend's names;
    the chain survives the JSON round trip; () turns it off."""
    s = Scene.from_dict(base(solver={"fallback_chain": ["bicgstab+ilu", "direct"]}))
    assert s.solver.fallback_chain == ("bicgstab+ilu", "direct")
    assert s.solver.chain().names == ("bicgstab+ilu", "direct")
    assert Scene.from_dict(base(solver=s.to_dict()["solver"])).solver == s.solver
    assert Scene.from_dict(base(solver={"fallback_chain": []})).solver.chain() is None
    assert Scene.from_dict(base()).solver.chain().names == ("gmres+ilu", "direct")
    with pytest.raises(UnknownNameError, match="valid backend names are: isph, petsc"):
        Scene.from_dict(base(solver={"backend": "trilinos"}))
    with pytest.raises(UnknownNameError, match="unknown preconditioner 'ilut'"):
        Scene.from_dict(base(solver={"fallback_chain": ["gmres+ilut"]}))
    with pytest.raises(InputError, match="fallback link 'gmres' must be"):
        Scene.from_dict(base(solver={"fallback_chain": ["gmres"]}))
    with pytest.raises(InputError, match=r"scene\.solver\.fallback_chain must be a list"):
        Scene.from_dict(base(solver={"fallback_chain": "gmres+ilu"}))


def test_python_scene_validates() -> None:
    s = Scene(
        "s",
        2,
        0.1,
        ((0, 0), (1, 1)),
        [FluidBlock((0, 0), (1, 1))],
        time=TimeSettings(t_end=math.inf),
    )
    s.check()  # an unbounded end time is allowed (a run is then stopped by its caller)
    with pytest.raises(InputError, match="jitter"):
        Scene("s", 2, 0.1, ((0, 0), (1, 1)), [FluidBlock((0, 0), (1, 1))], jitter=0.9).check()


def test_an_initial_position_of_the_wrong_shape_is_refused_by_name():
    import dataclasses

    from isph.apps.scenes import standing_wave as sw
    from isph.errors import InputError
    from isph.flow.simulation import Simulation

    scene = dataclasses.replace(sw.make_scene(6, 0.1), initial_position=lambda x: x[:, :1])
    with pytest.raises(InputError, match="initial_position"):
        Simulation(scene)
    moved = Simulation(sw.make_scene(6, 0.1)).particles
    assert moved.x[moved.fluid, 1].max() > sw.H - sw.H / 12  # the crest at the wall: raised


def test_a_given_particle_set_takes_the_scenes_initial_fields_and_is_checked_for_volume():
    """Issue: initial_velocity was silently ignored for given particles and a wrong
    volume accepted.  A resumed state keeps its own velocities (from_state)."""
    import dataclasses

    import numpy as np

    from isph.errors import InputError
    from isph.flow.build import build_particles
    from isph.flow.physics import Physics
    from isph.flow.scene import FluidBlock, Scene
    from isph.flow.simulation import Simulation

    def spin(x):
        return np.column_stack([-x[:, 1], x[:, 0]])

    box = FluidBlock((0.0, 0.0), (1.0, 1.0))
    scene = Scene(name="box", dim=2, dx=0.1, domain=((0.0, 0.0), (1.0, 1.0)), fluid=[box],
                  walls=("x-", "x+", "y-", "y+"))  # fmt: skip
    ps = build_particles(scene, Physics(scene))
    given = dataclasses.replace(scene, initial_velocity=spin)
    sim = Simulation(given, ps.take(np.arange(ps.n)))
    f = sim.particles.fluid
    assert np.array_equal(sim.particles.v[f], spin(sim.particles.x[f]))
    arrays, meta = sim.state()
    arrays = {**arrays, "particles.v": np.zeros_like(arrays["particles.v"])}
    assert not Simulation.from_state(given, arrays, meta).particles.v.any()
    heavy = ps.take(np.arange(ps.n))
    heavy.m[heavy.fluid] *= 10.0
    with pytest.raises(InputError, match=r"m / rho: fluid particles .* not within a factor 2"):
        Simulation(scene, heavy)


def test_the_scene_solver_settings_are_the_poisson_apis_options():
    """SolverSettings.options(rtol): one SolverOptions with the scene's names, its
    fallback chain built, checked as the Poisson API checks it."""
    from isph.flow.scene import SolverSettings
    from isph.poisson import SolverOptions

    s = SolverSettings(method="gmres", preconditioner="ilu", maxiter=7,
                       fallback_chain=("direct",))  # fmt: skip
    opts = s.options(1e-6)
    assert isinstance(opts, SolverOptions) and opts.check() is opts
    assert (opts.method, opts.preconditioner, opts.rtol, opts.maxiter, opts.backend) == (
        "gmres", "ilu", 1e-6, 7, "isph")
    assert [link.name for link in opts.fallback.links] == ["direct"]
    assert SolverSettings(fallback_chain=()).options(1e-8).fallback is None
