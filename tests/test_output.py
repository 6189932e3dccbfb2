"""Tests for isph.flow.run_output: frames of a run read back by meshio, pyvista and real ParaView,
a series that survives a kill, checkpoints and bit-for-bit restarts."""

from __future__ import annotations

import math

import numpy as np
import pytest
import pyvista
from scipy.spatial import cKDTree
from test_io import paraview_report, require_pvbatch
from tiny_scenes import SCENES, poiseuille, taylor_green

from isph.apps.scenes import hydrostatic
from isph.errors import InputError
from isph.flow.driver import Driver
from isph.flow.run_output import SERIES, RunOutput, frame_fields, load_simulation, resume
from isph.flow.simulation import Simulation
from isph.io import list_checkpoints, load_checkpoint, read_frame, read_pvd
from isph.kernels import get_kernel

FIELDS = {"velocity", "speed", "pressure", "density", "mass", "volume", "kind", "wall", "normal",
          "neighbours", "divergence", "id"}  # fmt: skip


class Recorder:
    """Observer keeping a copy of the particle arrays at every step's end time."""

    def __init__(self) -> None:
        self.states: dict[float, dict[str, np.ndarray]] = {}

    def __call__(self, sim, record) -> None:
        self.states[sim.t] = {k: v.copy() for k, v in sim.particles.arrays().items()}


def run(scene, directory, every=0.0, checkpoint_every=0.0, t_end=None, observers=()):
    sim = Simulation(scene)
    rec = Recorder()
    rec.states[sim.t] = {k: v.copy() for k, v in sim.particles.arrays().items()}
    sim.observers += [rec, *observers]
    out = RunOutput(directory, every, checkpoint_every)
    Driver(sim, out, progress=False).run(t_end)
    return sim, out, rec


def brute_force_counts(x: np.ndarray, radius: float, box: float | None) -> np.ndarray:
    tree = cKDTree(x, boxsize=box)
    return np.array([len(tree.query_ball_point(p, radius)) - 1 for p in x])


def test_frames_hold_the_state_at_their_times(tmp_path):
    scene = taylor_green(t_end=0.2)
    sim, _, rec = run(scene, tmp_path, every=0.05)
    pvd = read_pvd(tmp_path / f"{SERIES}.pvd")
    assert [e.time for e in pvd] == [0.0, 0.05, 0.1, 0.15, 0.2]
    # the run landed exactly on every frame time: the state there is a step's end state
    assert all(e.time in rec.states for e in pvd)
    radius = get_kernel(scene.kernel).support * scene.h
    for e in pvd:
        state = rec.states[e.time]
        x, data = read_frame(tmp_path / e.file, dim=2)
        assert set(data) == FIELDS
        np.testing.assert_array_equal(x, state["x"])
        np.testing.assert_array_equal(data["velocity"], state["v"])
        np.testing.assert_array_equal(data["pressure"], state["p"])
        np.testing.assert_array_equal(data["density"], state["rho"])
        np.testing.assert_array_equal(data["mass"], state["m"])
        np.testing.assert_array_equal(data["kind"], state["kind"])
        assert data["kind"].dtype == np.int8 and data["neighbours"].dtype == np.int32
        np.testing.assert_allclose(data["speed"], np.linalg.norm(state["v"], axis=1), rtol=1e-15)
        np.testing.assert_array_equal(data["neighbours"], brute_force_counts(x, radius, 1.0))
    # pyvista (VTK's reader) sees the same last frame, padded to 3D
    grid = pyvista.read(tmp_path / pvd[-1].file)
    np.testing.assert_array_equal(grid.points[:, :2], sim.particles.x)
    np.testing.assert_array_equal(grid.point_data["velocity"][:, :2], sim.particles.v)
    np.testing.assert_array_equal(grid.point_data["pressure"], sim.particles.p)


def test_extra_particle_arrays_become_fields(tmp_path):
    sim = Simulation(poiseuille())
    flag = (sim.particles.x[:, 1] > 0.9).astype(np.uint8)
    sim.particles.extra["free_surface"] = flag
    fields = frame_fields(sim, neighbours=False)
    assert "neighbours" not in fields
    np.testing.assert_array_equal(fields["free_surface"], flag)
    np.testing.assert_array_equal(fields["wall"], sim.particles.wall)


def test_divergence_and_free_surface_fields(tmp_path):
    """divergence is the step's post-projection div u (its max is the record's
    max_div); free_surface flags the top layer of a tank and nothing deep."""
    sim = Simulation(hydrostatic.make_scene(10, 0.05))
    assert set(frame_fields(sim, neighbours=False)) >= {"divergence", "free_surface"}
    rec = sim.step()
    fields = frame_fields(sim, neighbours=False)
    fluid = sim.particles.fluid
    assert np.abs(fields["divergence"][fluid]).max() == rec.max_div
    assert not fields["divergence"][~fluid].any()
    y = sim.particles.x[:, 1]
    flag = fields["free_surface"].astype(bool)
    top = fluid & (y > 1.0 - 0.1)  # H = 1, dx = 0.1: the top row
    assert flag[top].all() and not flag[fluid & (y < 0.7)].any() and not flag[~fluid].any()
    assert "free_surface" not in frame_fields(Simulation(poiseuille()), neighbours=False)


def test_paraview_reads_the_run_series(tmp_path):
    require_pvbatch()
    sim, out, rec = run(poiseuille(t_end=0.05), tmp_path, every=0.025)
    report = paraview_report(out.pvd_path)
    assert report["timesteps"] == [0.0, 0.025, 0.05]
    n = sim.particles.n
    for frame in report["frames"]:
        state = rec.states[frame["data_time"]]
        assert frame["points"] == frame["cells"] == n
        assert set(frame["arrays"]) == FIELDS
        assert frame["arrays"]["velocity"]["components"] == 3
        np.testing.assert_array_equal(np.array(frame["coordinates"])[:, :2], state["x"])
        np.testing.assert_array_equal(np.array(frame["arrays"]["pressure"]["values"]), state["p"])
        np.testing.assert_array_equal(np.array(frame["arrays"]["wall"]["values"]), state["wall"])


class Kill(Exception):
    pass


def test_series_after_a_kill_lists_exactly_the_complete_frames(tmp_path):
    scene = taylor_green(t_end=0.2)

    def kill(sim, record):
        if sim.t > 0.12:
            raise Kill

    with pytest.raises(Kill):
        run(scene, tmp_path, every=0.05, observers=[kill])
    entries = read_pvd(tmp_path / f"{SERIES}.pvd")
    assert [e.time for e in entries] == [0.0, 0.05, 0.1]
    listed = {(tmp_path / e.file).resolve() for e in entries}
    assert set((tmp_path / "frames").glob("*.vtu")) == {p for p in listed}
    assert not list(tmp_path.rglob("*.tmp-*"))
    for e in entries:
        read_frame(tmp_path / e.file)  # complete and readable
    # the last good state was checkpointed: resuming it reproduces the uninterrupted run
    sim, out = resume(tmp_path, taylor_green(t_end=0.2))
    assert 0.1 <= sim.t <= 0.12
    Driver(sim, out, progress=False).run()
    straight, _, _ = run(taylor_green(t_end=0.2), tmp_path / "straight", every=0.05)
    for k, v in straight.particles.arrays().items():
        np.testing.assert_array_equal(sim.particles.arrays()[k], v, err_msg=k)
    assert [e.time for e in read_pvd(out.pvd_path)] == [0.0, 0.05, 0.1, 0.15, 0.2]


@pytest.mark.parametrize("name", sorted(SCENES))
def test_restart_is_bit_for_bit(tmp_path, name):
    t_end = SCENES[name]().time.t_end
    every = t_end / 4
    straight, _, _ = run(SCENES[name](), tmp_path / "a", every, checkpoint_every=t_end / 2)
    first, out, _ = run(SCENES[name](), tmp_path / "b", every, t_end / 2, t_end=t_end / 2)
    del first, out  # a new process would know nothing but the files
    sim, out = resume(tmp_path / "b", SCENES[name]())
    assert sim.t == t_end / 2 and sim.steps == len(sim.records)
    Driver(sim, out, progress=False).run()
    assert sim.steps == straight.steps and sim.t == straight.t
    for k, v in straight.particles.arrays().items():
        np.testing.assert_array_equal(sim.particles.arrays()[k], v, err_msg=k)
    # the step state (warm starts, reused preconditioners and their source matrices)
    arrays_a, meta_a = straight.step_state.state_dict()
    arrays_b, meta_b = sim.step_state.state_dict()
    assert meta_a == meta_b and arrays_a.keys() == arrays_b.keys()
    for key, v in arrays_a.items():
        np.testing.assert_array_equal(arrays_b[key], v, err_msg=key)
    for a, b in zip(straight.records, sim.records, strict=True):
        assert (a.t, a.dt, a.iterations, a.residual, a.converged, a.max_div) == (
            b.t, b.dt, b.iterations, b.residual, b.converged, b.max_div,
        )  # fmt: skip
    frames_a, frames_b = read_pvd(tmp_path / "a" / "particles.pvd"), read_pvd(out.pvd_path)
    assert [e.time for e in frames_a] == [e.time for e in frames_b]
    for ea, eb in zip(frames_a, frames_b, strict=True):
        xa, da = read_frame(tmp_path / "a" / ea.file)
        xb, db = read_frame(tmp_path / "b" / eb.file)
        np.testing.assert_array_equal(xa, xb)
        for k in da:
            np.testing.assert_array_equal(da[k], db[k], err_msg=f"{k} at t = {ea.time}")


def test_checkpoints_hold_the_full_state_and_keep_the_last_two(tmp_path):
    scene = poiseuille(t_end=0.1)
    sim, _, _ = run(scene, tmp_path, checkpoint_every=0.025)
    found = list_checkpoints(tmp_path / "checkpoints")
    assert len(found) == 2 and found[-1][0] == sim.steps
    arrays, meta = load_checkpoint(found[-1][1])
    assert meta["t"] == sim.t == 0.1 and meta["steps"] == sim.steps
    assert meta["dt"] == sim.records[-1].dt
    assert meta["scene"] == scene.to_dict()
    for k, v in sim.particles.arrays().items():
        np.testing.assert_array_equal(arrays[f"particles.{k}"], v)
    np.testing.assert_array_equal(arrays["records.iterations"], [r.iterations for r in sim.records])
    np.testing.assert_array_equal(arrays["records.timings.solve"],
                                  [r.timings["solve"] for r in sim.records])  # fmt: skip
    state_arrays, state_meta = sim.step_state.state_dict()
    assert meta["state"] == state_meta
    for k, v in state_arrays.items():
        np.testing.assert_array_equal(arrays[f"state.{k}"], v, err_msg=k)
    back = load_simulation(found[-1][1], poiseuille())
    assert back.history().keys() == sim.history().keys()
    for k, v in sim.history().items():
        np.testing.assert_array_equal(back.history()[k], v)
    # the earlier checkpoint kept is the one at t = 0.075, a time the run landed on
    assert load_checkpoint(found[0][1])[1]["t"] == 0.075


def test_resume_drops_frames_after_the_checkpoint(tmp_path):
    run(taylor_green(t_end=0.2), tmp_path, every=0.05, checkpoint_every=0.1)
    # as if the run had died after writing frames 0.15 and 0.2 but before checkpointing 0.2
    latest = list_checkpoints(tmp_path / "checkpoints")[-1][1]
    assert load_checkpoint(latest)[1]["t"] == 0.2
    latest.unlink()
    sim, out = resume(tmp_path, taylor_green(t_end=0.2))
    assert sim.t == 0.1
    assert out.frame_times == [0.0, 0.05, 0.1]
    assert len(list((tmp_path / "frames").glob("*.vtu"))) == 3
    Driver(sim, out, progress=False).run()
    assert [e.time for e in read_pvd(out.pvd_path)] == [0.0, 0.05, 0.1, 0.15, 0.2]


def test_resume_refuses_a_different_scene(tmp_path):
    run(poiseuille(t_end=0.05), tmp_path)
    other = poiseuille()
    other.dx = 1 / 32
    with pytest.raises(InputError, match="dx"):
        resume(tmp_path, other)
    with pytest.raises(InputError, match="no checkpoint"):
        resume(tmp_path / "nothing", poiseuille())


def test_a_fresh_run_replaces_an_old_one(tmp_path):
    run(taylor_green(t_end=0.1), tmp_path, every=0.05, checkpoint_every=0.05)
    _, out, _ = run(poiseuille(t_end=0.02), tmp_path, every=0.01)
    assert out.frame_times == [0.0, 0.01, 0.02]
    assert len(list((tmp_path / "frames").glob("*.vtu"))) == 3
    assert [load_checkpoint(p)[1]["scene"]["name"]
            for _, p in list_checkpoints(tmp_path / "checkpoints")] == ["poiseuille"]  # fmt: skip


def test_output_intervals_are_validated(tmp_path):
    with pytest.raises(InputError, match="every"):
        RunOutput(tmp_path, every=-1.0)
    with pytest.raises(InputError, match="checkpoint_every"):
        RunOutput(tmp_path, checkpoint_every=float("nan"))


@pytest.mark.parametrize("every", [0.25 * math.sqrt(1.0 / (2 * 9.81)), 0.1, 1 / 3])
def test_output_times_advance_for_any_interval(tmp_path, every):
    """An interval whose multiples round (to 12 digits) back onto earlier ones, as
    0.25 sqrt(L / 2g) does at k = 1, must still give every k * every once, in order
    (the rounding made the schedule loop forever)."""
    out = RunOutput(tmp_path, every=every)
    times = out.stops(0.0, 24.5 * every)
    assert len(times) == 24 and np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times, every * np.arange(1, 25), rtol=1e-11)
