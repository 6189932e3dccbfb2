"""The stress suite: its quick rows (``pytest -m stress``) and its framework.

Each quick row compares with an independent answer inside the case (a direct
solve, an analytic solution, the particles that must be named); here a row must
pass, and the framework must report what the cases measured.
"""

from __future__ import annotations

import csv

import pytest

from isph.apps.cli import main
from isph.apps.stress import (
    CASES,
    Measurement,
    StressCase,
    StressRow,
    format_markdown,
    run_case,
    write_report,
)
from isph.apps.stress.runner import GROUPS, cases_for
from isph.errors import UnknownNameError

QUICK = cases_for(quick=True)

#: rows that fail today, with the diagnosis (strict: the test fails once they pass)
KNOWN_FAILURES: dict[str, str] = {}  # quick rows that fail, with the diagnosis (strict xfail)


@pytest.mark.stress
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[n]))
        if n in KNOWN_FAILURES
        else n
        for n in QUICK
    ],
)
def test_quick_row_passes(name: str) -> None:
    row = run_case(CASES.get(name), quick=True)
    assert row.passed, f"{name}: {row.measured}"
    assert row.mode == "quick" and row.seconds > 0 and row.criterion == CASES.get(name).criterion


def test_modes_and_order() -> None:
    full = cases_for(quick=False)
    assert set(QUICK) < set(full)  # the 1e6 rows are full-mode only
    assert all("quick" not in CASES.get(n).modes for n in set(full) - set(QUICK))
    groups = [CASES.get(n).group for n in full]
    assert groups == sorted(groups, key=GROUPS.index)  # rows grouped in table order
    assert cases_for(quick=True, names=["maxiter reached"]) == ["maxiter reached"]
    with pytest.raises(UnknownNameError, match="valid stress case names"):
        cases_for(quick=True, names=["no such case"])


def test_an_unexpected_exception_is_a_failed_row() -> None:
    def broken(quick: bool) -> Measurement:
        return Measurement(str(1 / 0), True)

    row = run_case(StressCase("broken", "poisson", "never raises", broken), quick=True)
    assert not row.passed and row.status == "FAIL"
    assert row.measured.startswith("unexpected ZeroDivisionError")


def test_report_round_trip(tmp_path) -> None:
    rows = [
        StressRow("a", "poisson", "quick", "x | y", "1.0e-8", True, 0.25),
        StressRow("b", "breakdown", "full", "z", "stagnated", False, 1.5),
    ]
    md_path, csv_path = write_report(rows, tmp_path / "out", header="# head\n")
    with open(csv_path, newline="") as fh:
        back = list(csv.DictReader(fh))
    assert [r["case"] for r in back] == ["a", "b"]
    assert [r["status"] for r in back] == ["pass", "FAIL"]
    assert back[0]["criterion"] == "x | y" and float(back[1]["seconds"]) == 1.5
    md = md_path.read_text()
    assert md == format_markdown(rows, "# head\n")
    assert md.startswith("# head") and "x \\| y" in md and "1 of 2 hard cases passed" in md
    assert sum(line.startswith("| ") for line in md.splitlines()) == 2 + len(rows)  # head, rule


def test_cli_runs_and_writes(tmp_path, capsys) -> None:
    out = tmp_path / "stress"
    code = main(["stress", "--quick", "--case", "maxiter reached", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0 and "1 of 1 hard cases passed" in text
    with open(out / "stress.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["case"] for r in rows] == ["maxiter reached"] and rows[0]["status"] == "pass"
    assert main(["stress", "--list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in CASES)


def test_a_long_row_continues_from_its_checkpoint_as_if_never_stopped(tmp_path, monkeypatch):
    """The resumable cavity row's run, stopped at t = 0.3 and run again to 0.5,
    ends in the state (particles and the watch's sums) of one run to 0.5; run once
    more, it takes no step and keeps its sums."""
    from dataclasses import replace

    import numpy as np

    from isph.apps.scenes import cavity
    from isph.apps.stress import flow_cases
    from isph.flow import order

    monkeypatch.setattr(flow_cases, "CHECKPOINT_EVERY", 0.1)
    monkeypatch.setattr(order, "REORDER_EVERY", 7)  # re-sorts on both sides of the stop
    scene = cavity.make_scene(10, 3200.0, 0.5)

    def run(t_end: float, directory):
        return flow_cases._run(replace(scene, time=replace(scene.time, t_end=t_end)),
                               open_top=False, watch_type=flow_cases.Regularity,
                               directory=directory)  # fmt: skip

    whole, seen = run(0.5, tmp_path / "whole")
    run(0.3, tmp_path / "parts")
    parts, watched = run(0.5, tmp_path / "parts")
    assert watched.resumed_at == [pytest.approx(0.3)] and seen.resumed_at == []
    assert parts.steps == whole.steps > 0
    np.testing.assert_array_equal(parts.particles.x, whole.particles.x)
    np.testing.assert_array_equal(parts.particles.v, whole.particles.v)
    state, expected = watched.state(), seen.state()
    state.pop("resumed_at"), expected.pop("resumed_at")
    assert state == expected and len(state["energy"]) == whole.steps + 1
    # a finished run, run again, takes no step and reports the same sums
    again, reread = run(0.5, tmp_path / "whole")
    assert again.steps == whole.steps and reread.resumed_at == [pytest.approx(0.5)]
    state = reread.state()
    state.pop("resumed_at")
    assert state == expected
    other = replace(scene, effects={**scene.effects, "viscosity": {"nu": 1e-3}})
    fresh, restarted = flow_cases._run(other, open_top=False, watch_type=flow_cases.Regularity,
                                       directory=tmp_path / "parts")  # fmt: skip
    assert restarted.resumed_at == [] and fresh.t == pytest.approx(0.5)  # not the Re 3200 run


def test_the_stress_command_keeps_a_long_rows_run_in_its_folder(tmp_path) -> None:
    """A resumable case gets ``<out>/runs/<slug>`` in full mode, nothing in quick mode."""
    got = []

    def long_case(quick: bool, directory=None) -> Measurement:
        got.append(directory)
        return Measurement("ran", True)

    case = StressCase("long one, Re 5", "simulator", "c", long_case, resumable=True)
    run_case(case, quick=False, workdir=tmp_path)
    run_case(case, quick=True, workdir=tmp_path)
    assert got == [tmp_path / "runs" / "long_one_re_5", None]
