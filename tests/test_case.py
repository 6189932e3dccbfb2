"""Tests for isph.apps.case: the common options of case scripts and run_case."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from tiny_scenes import NU_TG, taylor_green

import isph.flow.projection
import isph.flow.simulation
from isph.apps.case import CaseOptions, apply_arguments, case_arguments, run_case
from isph.errors import InputError, SolverBreakdownError, UnknownNameError
from isph.flow.projection import STAGES
from isph.io import read_pvd


def parse(argv, **defaults):
    return case_arguments("tiny Taylor-Green", {"case": "tg", **defaults}).parse_args(argv)


def energy_error(sim) -> dict:
    """Kinetic energy against the decay E0 exp(-16 pi^2 nu t) of the Taylor-Green flow."""
    e0, e = sim.records[0].kinetic_energy, sim.records[-1].kinetic_energy
    t0, t = sim.records[0].t, sim.records[-1].t
    return {"energy_rel_error": abs(e / e0 / math.exp(-16 * math.pi**2 * NU_TG * (t - t0)) - 1)}


def test_options_and_their_defaults():
    args = parse([], nx=16, t_end=2.0)
    assert (args.case, args.nx, args.t_end, args.out) == ("tg", 16, 2.0, "output/tg")
    assert args.method is args.rtol is args.output_every is args.resume is None
    assert not args.quiet
    assert parse(["--resume", "there", "--out", "elsewhere"]).out == "there"
    args = parse(
        "--nx 8 --t-end 0.5 --out o --method gmres --preconditioner ilu --rtol 1e-6 "
        "--weights bonet --output-every 0 --checkpoint-every 0.1 --quiet".split()
    )
    assert (args.nx, args.t_end, args.out, args.method, args.preconditioner) == (
        8, 0.5, "o", "gmres", "ilu",
    )  # fmt: skip
    assert (args.rtol, args.weights, args.output_every, args.checkpoint_every, args.quiet) == (
        1e-6, "bonet", 0.0, 0.1, True,
    )  # fmt: skip


@pytest.mark.parametrize(
    "argv, complaint",
    [
        ("--method fast", "invalid choice: 'fast'"),
        ("--output-every -1", ">= 0"),
        ("--t-end 0", "positive"),
        ("--nx 0", ">= 1"),
        ("--rtol x", "not a number"),
    ],
)
def test_bad_options_are_clear_errors(capsys, argv, complaint):
    with pytest.raises(SystemExit) as info:
        parse(argv.split())
    assert info.value.code == 2 and complaint in capsys.readouterr().err


def test_unknown_defaults_are_refused():
    with pytest.raises(InputError, match="unknown defaults"):
        case_arguments("x", {"n_x": 3})


def test_help_names_the_scene_defaults(capsys):
    with pytest.raises(SystemExit):
        parse(["--help"], nx=32)
    out = " ".join(capsys.readouterr().out.split())
    assert "(default: 32)" in out and "(default: output/tg)" in out
    assert "(default: the scene's)" in out


def test_apply_arguments_overrides_only_what_is_given():
    scene = taylor_green()
    args = parse("--method gmres --t-end 0.5 --output-every 0.1 --out somewhere".split())
    new = apply_arguments(scene, args)
    assert new.solver.method == "gmres" and new.solver.preconditioner == scene.solver.preconditioner
    assert new.time.t_end == 0.5 and new.time.cfl == scene.time.cfl
    assert (new.output.directory, new.output.every) == ("somewhere", 0.1)
    assert new.output.checkpoint_every == scene.output.checkpoint_every
    assert scene.solver.method == "qmr" and scene.time.t_end == 0.2  # the original is untouched
    with pytest.raises(InputError, match="rtol"):
        apply_arguments(scene, parse(["--rtol", "2"]))
    slower = apply_arguments(scene, parse(["--cfl", "0.05"]))
    assert slower.time.cfl == 0.05 and slower.time.t_end == scene.time.t_end


def test_backend_option_and_names_checked_against_it():
    scene = taylor_green()
    new = apply_arguments(scene, parse("--backend isph --preconditioner ilu".split()))
    assert (new.solver.backend, new.solver.preconditioner) == ("isph", "ilu")
    older = dataclasses.replace(scene, solver=dataclasses.replace(scene.solver, backend="scipy"))
    assert older.check().solver.backend == "scipy"  # a scene file's older name still runs
    # BoomerAMG is offered (a petsc name) but the scipy backend refuses it, naming its own
    with pytest.raises(UnknownNameError, match="valid preconditioner names are: none, jacobi"):
        apply_arguments(scene, parse(["--preconditioner", "hypre"]))


def test_run_case_writes_the_summary(tmp_path, capsys):
    out = tmp_path / "tg"
    drawn = []

    def figures(sim, directory):
        drawn.append((sim.t, directory))

    args = parse(["--out", str(out), "--output-every", "0.05"])
    summary = run_case(taylor_green(), args, validate=energy_error, figures=figures)
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    assert summary["particles"] == 256 and summary["steps"] > 0
    assert summary["status"] == "completed" and summary["t"] == 0.2
    assert summary["active_effects"] == ["viscosity", "periodic"]
    assert math.isclose(summary["ms_per_step"], 1e3 * summary["wall_time_s"] / summary["steps"])
    split = summary["time_split_s"]
    assert set(split) == set(STAGES) and sum(split.values()) > 0
    assert summary["solver"]["method"] == "qmr" and summary["solver"]["iterations_max"] > 0
    assert summary["output"]["frames"] == 5 and summary["arguments"]["output_every"] == 0.05
    assert drawn == [(0.2, out)]
    # the validation errors are the ones validate computed (the run is coarse: a loose bound)
    err = summary["validation"]["energy_rel_error"]
    assert 0 <= err < 0.5
    printed = capsys.readouterr().out
    assert "energy_rel_error" in printed and "time split" in printed and "256 fluid" in printed


def test_run_case_takes_typed_options(tmp_path):
    """run_case reads a CaseOptions (the command line converts to one, the case's own
    options in `extra`): a program building the options runs the same case, with the
    same summary arguments, as the parsed command line."""
    parser = case_arguments("tiny Taylor-Green", {"case": "tg"})
    parser.add_argument("--re", type=float, default=100.0)
    args = parser.parse_args(["--out", str(tmp_path / "a"), "--output-every", "0", "--quiet",
                              "--re", "50"])  # fmt: skip
    opts = CaseOptions.from_namespace(args)
    assert opts.extra == {"re": 50.0} and opts.quiet and opts.output_every == 0.0
    assert CaseOptions.from_namespace(opts) is opts
    by_hand = CaseOptions(case="tg", out=str(tmp_path / "b"), output_every=0.0, quiet=True,
                          extra={"re": 50.0})  # fmt: skip
    a = run_case(taylor_green(0.05), args)
    b = run_case(taylor_green(0.05), by_hand)
    assert a["steps"] == b["steps"] and a["t"] == b["t"]
    assert {k: v for k, v in a["arguments"].items() if k != "out"} == {
        k: v for k, v in b["arguments"].items() if k != "out"
    }
    assert a["arguments"]["re"] == 50.0
    assert apply_arguments(taylor_green(), CaseOptions(cfl=0.05)).time.cfl == 0.05


def test_run_case_resumes_a_run(tmp_path, capsys):
    out = tmp_path / "tg"
    run_case(taylor_green(), parse(f"--out {out} --output-every 0.05 --t-end 0.1 --quiet".split()))
    line = capsys.readouterr().out.strip()
    assert line.startswith("taylor_green: completed at t = 0.1,")
    summary = run_case(taylor_green(), parse(f"--resume {out} --t-end 0.2 --quiet".split()),
                       validate=energy_error)  # fmt: skip
    assert summary["t"] == 0.2 and summary["t_start"] == 0.1
    assert [e.time for e in read_pvd(out / "particles.pvd")] == [0.0, 0.05, 0.1, 0.15, 0.2]
    straight = run_case(taylor_green(), parse(f"--out {tmp_path / 's'} --checkpoint-every 0.1 "
                                              "--output-every 0.05 --quiet".split()),
                        validate=energy_error)  # fmt: skip
    assert summary["steps"] == straight["steps"]
    assert summary["validation"] == straight["validation"]


class Tally:
    """A stateful observer: the times of the steps it saw."""

    def __init__(self) -> None:
        self.times: list[float] = []

    def __call__(self, sim, record) -> None:
        self.times.append(sim.t)

    def state(self) -> dict:
        return {"times": list(self.times)}

    def restore(self, state: dict) -> None:
        self.times = list(state["times"])


def test_a_resumed_run_keeps_its_observers_state(tmp_path):
    """Stopped at t = 0.1 and resumed to 0.2, an observer with state() / restore()
    has seen every step of the run, as in one run to 0.2 (a plain one only its own)."""
    out, kept, plain, whole = tmp_path / "tg", Tally(), [], Tally()
    run_case(taylor_green(), parse(f"--out {out} --t-end 0.1 --quiet".split()),
             observers=[Tally()])  # fmt: skip
    summary = run_case(taylor_green(), parse(f"--resume {out} --t-end 0.2 --quiet".split()),
                       observers=[kept, lambda sim, rec: plain.append(sim.t)])  # fmt: skip
    run_case(taylor_green(), parse(f"--out {tmp_path / 's'} --checkpoint-every 0.1 --quiet"
                                   .split()), observers=[whole])  # fmt: skip
    assert kept.times == whole.times and len(kept.times) == summary["steps"]
    assert plain == whole.times[-len(plain) :] and 0 < len(plain) < summary["steps"]


def test_the_cavity_window_state_round_trips() -> None:
    from isph.apps.scenes.cavity import CenterlineWindow

    window = CenterlineWindow(100.0, 0.0)
    window.samples = [(0.25, *(np.arange(4.0) * k for k in range(1, 5)))]
    back = CenterlineWindow(100.0, 0.0)
    back.restore(json.loads(json.dumps(window.state())))
    assert back.samples[0][0] == 0.25
    for a, b in zip(back.samples[0][1:], window.samples[0][1:], strict=True):
        np.testing.assert_array_equal(a, b)


def test_run_case_lands_on_the_stops_and_calls_the_observers(tmp_path):
    seen = []
    summary = run_case(
        taylor_green(t_end=0.1), parse(["--out", str(tmp_path), "--quiet"]),
        observers=[lambda sim, rec: seen.append((sim.t, rec))], stops=[0.033, 0.077, 0.5],
    )  # fmt: skip
    times = [t for t, _ in seen]
    assert 0.033 in times and 0.077 in times and times[-1] == 0.1
    assert len(seen) == summary["steps"] and all(t == rec.t for t, rec in seen)


def test_run_case_cannot_resume_nothing(tmp_path):
    with pytest.raises(SystemExit, match="cannot resume: no checkpoint"):
        run_case(taylor_green(), parse(["--resume", str(tmp_path / "none"), "--quiet"]))


def test_run_case_reports_a_breakdown(tmp_path, monkeypatch, capsys):
    real = isph.flow.projection.advance

    def advance(ps, scene, physics, t, dt, cache):
        rec = real(ps, scene, physics, t, dt, cache)
        if t > 0.1:
            raise SolverBreakdownError(f"a fluid particle moved 3 dx in the step at t = {t:.6g}")
        return rec

    monkeypatch.setattr(isph.flow.simulation, "advance", advance)
    out = tmp_path / "tg"
    seen = {}

    def validate(sim):
        seen["t"] = sim.t
        return {"ke": float(sim.records[-1].kinetic_energy)}

    def figures(sim, directory):
        (directory / "figure.txt").write_text(f"{sim.t}")

    with pytest.raises(SystemExit) as info:
        run_case(taylor_green(), parse(["--out", str(out), "--quiet"]), validate, figures)
    assert "taylor_green: run stopped at step" in str(info.value.code)
    assert "moved 3 dx" in str(info.value.code)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "breakdown" and "moved 3 dx" in summary["message"]
    assert summary["t"] > 0.1
    # the last good state was validated and drawn (what was computed is kept)
    assert seen["t"] == summary["t"] and float((out / "figure.txt").read_text()) == summary["t"]
    assert summary["validation"]["ke"] > 0
    assert np.isfinite(summary["wall_time_s"])
