"""Every case script runs a few steps from its command line: its options reach the
scene, its validation reads the run and it writes its table (the scripts are thin
wrappers around :mod:`isph.apps.scenes`)."""

from __future__ import annotations

import pytest
from conftest import CASES

#: script -> (options of a run of a few steps, fluid particles those options make,
#: bounds on validation entries (measured well inside), the table it writes)
SMOKE = {
    "lid_driven_cavity": (  # a still cavity scores 0.46 in u: the lid has moved
        ["--nx", "10", "--t-end", "0.02"], 10 * 10, {"rms_u_vs_ghia": 0.4},  # 0.30
        "centerline_u.csv",
    ),
    "taylor_green": (
        ["--nx", "10", "--t-end", "0.05"], 10 * 10, {"decay_rate_error": 0.1},  # 0.031
        "energy.csv",
    ),
    "poiseuille": (  # the periodic length is 8 dx
        ["--nx", "8", "--t-end", "0.025"], 8 * 8,
        {"max_error_over_umax_t0.0225": 0.02, "max_error_over_umax_final": 0.02},  # 0.005
        "profiles.csv",
    ),
    "hydrostatic": (
        ["--nx", "6", "--t-end", "0.1"], 6 * 6,
        {"max_pressure_error_over_rho_g_H": 1e-3, "max_speed_over_sqrt_gH": 1e-3},  # 1e-15
        "pressure.csv",
    ),
    "hydrostatic_3d": (
        ["--nx", "4", "--t-end", "0.05"], 4**3,
        {"max_pressure_error_over_rho_g_H": 1e-10, "max_speed_over_sqrt_gH": 1e-10},  # 3e-15, 7e-16
        "pressure.csv",
    ),
    "dam_break": (  # a column nx wide and 2 nx high
        ["--nx", "6", "--T-end", "0.3"], 6 * 12,
        {"front_rms_error": 0.2, "particles_outside_tank": 1},  # 0.083, 0
        "front.csv",
    ),
    "dam_break_3d": (  # and nx / 2 across
        ["--nx", "4", "--T-end", "0.1"], 4 * 2 * 8,
        {"front_rms_error": 0.3, "particles_outside_tank": 1},  # 0.12, 0
        "front.csv",
    ),
    "dam_break_obstacle": (  # nx 10 (the box 2 particles wide) to T = 3: the surge hits it
        ["--nx", "10", "--T-end", "3"], 10 * 20,
        {"particles_outside_tank": 1, "fluid_in_obstacle": 1},  # 0, 0
        "forces.csv",
    ),
    "elliptical_drop": (  # a disk 10 particles across: 72 particles
        ["--nx", "10"], 72, {"axes_error": 0.05, "kinetic_change": 0.1},  # 0.026, 0.052
        "drop.csv",
    ),
    "periodic_cylinders": (  # 10 across the cell, a fifth solid: 76 fluid particles
        ["--nx", "10", "--t-end", "0.05"], 76, {"steady": 1.0},
        "forces.csv",
    ),
    "schaefer_turek": (  # 5 across the diameter, to t = 0.2: the start-up's drag (8.96)
        ["--res", "5", "--t-end", "0.2"], 2177, {"cd": 20.0, "dp": 1.0},  # 0.13
        "forces.csv",
    ),
    "standing_wave": (  # 2 nx across the tank, nx deep; three zero crossings
        ["--nx", "10", "--periods", "1.5"], 20 * 10, {"period_error": 0.2},  # 0.115
        "wave.csv",
    ),
}  # fmt: skip


def test_every_case_script_has_a_smoke_test() -> None:
    assert sorted(p.stem for p in CASES.glob("*.py")) == sorted(SMOKE)


@pytest.mark.parametrize("name", SMOKE)
def test_case_script_runs_validates_and_writes_its_table(run_case_script, name: str) -> None:
    options, particles, bounds, table = SMOKE[name]
    summary = run_case_script(name, *options)
    assert summary["status"] == "completed" and summary["steps"] > 0
    assert summary["case"] == name and summary["particles"] == particles
    errors = summary["validation"]
    assert {k: errors[k] for k in bounds if not 0 <= errors[k] < bounds[k]} == {}
    assert (summary["out"] / table).is_file()
