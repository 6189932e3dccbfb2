"""Every case script runs a few steps from its command line, validates and writes
its table (the scripts are thin wrappers around :mod:`isph.scenes`)."""

from __future__ import annotations

import math

import pytest
from conftest import CASES

#: script -> (options of a run of a few steps, validation keys, the table it writes)
SMOKE = {
    "lid_driven_cavity": (["--nx", "10", "--t-end", "0.02"], "rms_u_vs_ghia", "centerline_u.csv"),
    "taylor_green": (["--nx", "10", "--t-end", "0.05"], "decay_rate_error", "energy.csv"),
    "poiseuille": (["--nx", "8", "--t-end", "0.025"], "max_error_over_umax_t0.0225",
                   "profiles.csv"),
    "hydrostatic": (["--nx", "6", "--t-end", "0.1"], "max_speed_over_sqrt_gH", "pressure.csv"),
    "hydrostatic_3d": (["--nx", "4", "--t-end", "0.05"], "max_speed_over_sqrt_gH",
                       "pressure.csv"),
    "dam_break": (["--nx", "6", "--T-end", "0.3"], "front_rms_error", "front.csv"),
    "dam_break_3d": (["--nx", "4", "--T-end", "0.1"], "front_rms_error", "front.csv"),
}  # fmt: skip


def test_every_case_script_has_a_smoke_test() -> None:
    assert sorted(p.stem for p in CASES.glob("*.py")) == sorted(SMOKE)


@pytest.mark.parametrize("name", SMOKE)
def test_case_script_runs_validates_and_writes_its_table(run_case_script, name: str) -> None:
    options, key, table = SMOKE[name]
    summary = run_case_script(name, *options)
    assert summary["status"] == "completed" and summary["steps"] > 0
    assert summary["case"] == name
    assert math.isfinite(summary["validation"][key])
    assert (summary["out"] / table).is_file()
