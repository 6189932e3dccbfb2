"""isph study: the quick studies' CSVs hold what must hold, and the auto tolerance rule.

The studies run once per module (``isph study NAME --quick`` through the CLI)
and the tests read the CSV they wrote: error falls with resolution where the
scheme converges, every method reaches the direct solution, the time split adds
up, and rtol = auto loses no accuracy against 1e-8.  No exact numbers.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from isph.apps.cli import main as isph_main
from isph.apps.studies.command import auto_rtol, discretisation_error, rtol_for_error
from isph.apps.studies.poisson_findings import laplacian_payoff, preconditioner_ranking
from isph.apps.studies.records import observed_orders, pareto_front, read_rows
from isph.flow.projection import STAGES
from isph.poisson import solve_poisson
from isph.poisson.gallery import box_problem
from isph.poisson.tolerance import RTOL_CEILING, RTOL_FLOOR, length_scale

PARTS = ("neighbours_s", "assembly_s", "preconditioner_s", "solve_s", "tolerance_s")


def _study(tmp_path_factory, name: str, *options: str) -> tuple[list[dict], object]:
    out = tmp_path_factory.mktemp(name)
    assert isph_main(["study", name, "--quick", "--quiet", "--out", str(out), *options]) == 0
    return read_rows(out / "runs.csv"), out


@pytest.fixture(scope="module")
def poisson(tmp_path_factory):
    return _study(tmp_path_factory, "poisson", "--repeat", "2")


@pytest.fixture(scope="module")
def rows(poisson):
    return poisson[0]


def _ok(rows, **match):
    return [r for r in rows if r["status"] == "ok" and all(r.get(k) == v for k, v in match.items())]


def _series(rows, *keys):
    out = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return {k: sorted(v, key=lambda r: r["m"]) for k, v in out.items()}


# --- the Poisson study -------------------------------------------------------------


def test_consistent_error_falls_with_resolution_at_second_order(rows):
    runs = _ok(rows, sweep="resolution", laplacian="consistent", rtol="1e-08")
    series = _series(runs, "dim", "particles")
    assert len(series) >= 6
    for key, s in series.items():
        assert len(s) >= 3, key
        errors = [r["error"] for r in s]
        assert all(b < a for a, b in itertools.pairwise(errors)), (key, errors)
        assert s[-1]["observed_order"] > 1.4, (key, s[-1]["observed_order"])


def test_brookshaw_on_disordered_particles_is_shown_not_converging(rows):
    """The known failure is in the table: a per-cent error that does not fall like h^2."""
    for particles in ("jittered", "random"):
        s = _ok(rows, sweep="resolution", laplacian="brookshaw", rtol="1e-08", dim=2,
                particles=particles)  # fmt: skip
        s.sort(key=lambda r: r["m"])
        assert s[-1]["error"] > 5e-3
        assert s[-1]["error"] > 0.25 * s[0]["error"]  # h^2 would give (8/24)^2 = 0.11


def test_every_method_reaches_the_direct_solution_within_its_tolerance(rows):
    runs = [r for r in rows if r["sweep"] == "solvers" and r["status"] == "ok"]
    assert len(runs) >= 100
    for r in runs:
        assert r["converged"] == 1, r
        # ||u - u_direct|| / ||u_direct|| <= amplification * rtol, amplification <= sqrt(n)
        assert r["solution_diff"] <= math.sqrt(r["n"]) * r["rtol_value"], r
        assert r["error"] == pytest.approx(r["error_direct"], rel=1e-3)


def test_non_symmetric_combinations_are_refused_not_failed(rows):
    solver_rows = [r for r in rows if r["sweep"] == "solvers"]
    refused = {(r["method"], r["preconditioner"]) for r in solver_rows if r["status"] == "refused"}
    assert all(r["laplacian"] == "consistent" for r in solver_rows if r["status"] == "refused")
    assert refused == {
        (m, p)
        for m, p in itertools.product({r["method"] for r in solver_rows},
                                      {r["preconditioner"] for r in solver_rows})
        if m == "cg" or p == "ic"
    }  # fmt: skip
    assert not [r for r in rows if r["status"] == "failed"]


def test_timings_are_positive_and_their_parts_add_up(rows):
    runs = [r for r in rows if r["status"] == "ok"]
    gaps = []
    for r in runs:
        parts = [r[k] for k in PARTS]
        assert min(parts) >= 0.0 and r["total_s"] > 0.0
        assert sum(parts) <= r["total_s"] * 1.001  # nothing counted twice
        gaps.append(r["total_s"] - sum(parts))
    # a fixed cost outside the stages (validation, the residual check, threadpoolctl's
    # limit: 0.3 - 5 ms a call) is not attributed to any; medians, because on a shared
    # machine a solve preempted between two stage timers loses 10 ms and more to none
    assert np.median(gaps) <= 0.005
    # where that cost is small (the longest runs), the parts add up within 10 %;
    # the longest runs, not a time threshold, so a faster solver keeps the test
    long = sorted(runs, key=lambda r: r["total_s"])[-8:]
    assert len(long) == 8 and long[0]["total_s"] >= 0.03
    share = [1.0 - sum(r[k] for k in PARTS) / r["total_s"] for r in long]
    assert np.median(share) <= 0.10 and max(share) <= 0.30, share


def test_auto_tolerance_keeps_the_error_and_spends_fewer_iterations(rows):
    pairs = {}
    for r in rows:
        if r["status"] == "ok" and r["sweep"] in ("resolution", "problems", "tolerance"):
            key = (r["sweep"], r["dim"], r["m"], r["problem"], r["particles"], r["laplacian"])
            pairs.setdefault(key, {})[r["rtol"]] = r
    pairs = [(p["auto"], p["1e-08"]) for p in pairs.values() if {"auto", "1e-08"} <= set(p)]
    assert len(pairs) >= 40
    for auto, tight in pairs:
        assert auto["error"] <= 1.05 * tight["error"], (auto, tight)
        assert auto["iterations"] <= tight["iterations"]
    assert sum(a["iterations"] < t["iterations"] for a, t in pairs) >= 0.8 * len(pairs)


def test_loose_tolerances_lose_accuracy_and_tight_ones_reach_the_direct_error(rows):
    for lap in ("consistent", "brookshaw"):
        runs = {r["rtol"]: r for r in _ok(rows, sweep="tolerance", laplacian=lap)}
        assert runs["1e-02"]["error"] > 1.5 * runs["1e-02"]["error_direct"]
        assert runs["1e-10"]["error"] == pytest.approx(runs["1e-10"]["error_direct"], rel=1e-3)
        its = [runs[f"1e-{k:02d}"]["iterations"] for k in range(2, 11)]
        assert its == sorted(its)


def test_pareto_front_in_the_report_is_not_dominated(poisson):
    rows, out = poisson
    text = (out / "results.md").read_text()
    assert "## Pareto front" in text
    for name in ("error_vs_time", "convergence_order", "iterations_vs_n", "tolerance"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    res = _ok(rows, sweep="resolution")
    for dim in (2, 3):
        pts = [(r["total_s"], r["error"]) for r in res if r["dim"] == dim]
        front = pareto_front(*zip(*pts, strict=True))
        for i in front:
            c, e = pts[i]
            assert not any(c2 <= c and e2 < e for c2, e2 in pts)


def test_report_conclusions_match_a_brute_force_reading_of_the_rows(poisson):
    rows, out = poisson
    text = (out / "results.md").read_text()
    assert text.index("## Conclusions") < text.index("## Convergence orders")
    assert "## All runs" not in text  # every run is in runs.csv only
    converged = [r for r in rows if r["sweep"] == "solvers" and r.get("converged") == 1]
    for rank in preconditioner_ranking(rows, min_total=0.0):
        group = [r for r in converged if (r["dim"], r["m"], r["laplacian"]) ==
                 (rank["dim"], rank["m"], rank["laplacian"])]  # fmt: skip
        fastest = min(group, key=lambda r: r["total_s"])
        assert rank["total_s"] == fastest["total_s"]
        assert rank["preconditioner"] == fastest["preconditioner"]
        assert rank["margin"] >= 1.0
    res = [r for r in rows if r["sweep"] == "resolution" and r["rtol"] == "1e-08"
           and r["status"] == "ok"]  # fmt: skip
    payoff = laplacian_payoff(rows)
    assert payoff
    for p in payoff:
        same = [r for r in res if (r["dim"], r["particles"]) == (p["dim"], p["particles"])]
        finest = max((r for r in same if r["laplacian"] == p["laplacian"]), key=lambda r: r["n"])
        assert p["error"] == finest["error"]
        good = [r for r in same if r["laplacian"] == "consistent" and r["error"] <= p["error"]]
        if good:
            assert p["consistent_s"] == min(r["total_s"] for r in good)
        else:
            assert p.get("consistent_s") is None


# --- the rule and the helpers ---------------------------------------------------------


def test_report_verdicts_follow_the_numbers(monkeypatch):
    """The report's verdicts were fixed prose ("stall", "it does not pay", "tighter than
    needed") whatever the numbers said: each is now chosen from them, both ways."""
    from isph.apps.studies import poisson_report as report

    assert report.convergence_verb([0.1, 0.3]) == "stall at"
    assert report.convergence_verb([0.1, 1.9]) == "reach"
    assert "does not pay" in report.accuracy_gain(1e-3, 2e-3)
    assert report.accuracy_gain(1e-3, 2.5e-4) == "the consistent Laplacian is x4.0 more accurate"
    assert report.tightness([1.0, 1.0]) == "1e-8 was needed in every problem"
    assert report.tightness([100.0, 1e4]) == "1e-8 is 100-10,000 times tighter than needed"
    assert report.tightness([1.0, 50.0]).endswith("(needed in 1 of 2)")
    # through the report's Laplacian lines: a converging radial Laplacian on disordered
    # particles, which the consistent one never matches, and a full lattice where the
    # consistent one is the more accurate
    pay = [{"dim": 2, "particles": "jittered", "laplacian": "brookshaw", "n": 4096,
            "error": 1e-4, "total_s": 1.0, "order": 1.8, "cost_same_n": None},
           {"dim": 2, "particles": "lattice-full", "laplacian": "brookshaw_normalised",
            "n": 4096, "error": 1e-3, "total_s": 1.0, "order": 2.0}]  # fmt: skip
    orders = [{"dim": 2, "particles": "lattice-full", "laplacian": "consistent",
               "error_finest": 1e-5}]  # fmt: skip
    monkeypatch.setattr(report, "laplacian_payoff", lambda rows: pay)
    monkeypatch.setattr(report, "convergence_orders", lambda rows: orders)
    first, second = report.laplacian_lines([])
    assert "brookshaw(_normalised) reach 1.0e-04" in first and "stall" not in first
    assert "does not reach that error at any n" in first
    assert "is x100.0 more accurate" in second and "does not pay" not in second



def test_pareto_front_matches_brute_force():
    rng = np.random.default_rng(3)
    cost, err = rng.random(200), rng.random(200)
    brute = {
        i for i in range(200)
        if not any((cost[j] <= cost[i] and err[j] < err[i]) or
                   (cost[j] < cost[i] and err[j] <= err[i]) for j in range(200))
    }  # fmt: skip
    assert set(pareto_front(cost, err).tolist()) == brute


def test_observed_orders_of_a_power_law():
    h = np.array([0.1, 0.05, 0.025])
    orders = observed_orders(h, 3.0 * h**2.5)
    assert orders[0] is None
    assert orders[1:] == pytest.approx([2.5, 2.5])


def test_length_scale_of_a_plane_wave_is_one_over_its_wavenumber():
    # data f = cos(a . x) on a box large enough that the L / pi cap does not bind
    a = np.array([2.3, 1.7])
    g = np.stack(np.meshgrid(*[np.linspace(0, 3, 91)] * 2, indexing="ij"), -1).reshape(-1, 2)
    f = np.cos(g @ a + 0.3)
    ell = length_scale(g, 1.5 / 30, [(f, np.ones(len(f), bool))])
    assert ell == pytest.approx(1 / np.linalg.norm(a), rel=0.05)
    # no varying data: the longest wave that fits
    assert length_scale(g, 0.05, []) == pytest.approx(3 / np.pi)


@pytest.mark.parametrize(("dim", "m"), [(2, 24), (2, 48), (3, 10)])
def test_estimated_error_does_not_exceed_the_measured_error(dim, m):
    """Underestimating is the safe side: the rule then only saves less."""
    p = box_problem(dim, m, disorder="jittered")
    res = solve_poisson(**p.arguments(), laplacian="consistent", rtol=1e-12)
    est = auto_rtol(**p.arguments(), laplacian="consistent")
    assert est.estimated_error <= p.error(res.u) <= 3 * est.estimated_error
    assert est.rtol == pytest.approx(est.estimated_error / math.sqrt(p.n))


def test_rule_scales_and_clips():
    # second order: half the support radius, a quarter of the error
    e1, e2 = (discretisation_error("consistent", r, 1.0) for r in (0.2, 0.1))
    assert e1 / e2 == pytest.approx(4.0)
    # brookshaw is inconsistent: its estimate has a floor that does not fall with h
    assert discretisation_error("brookshaw", 1e-4, 1.0) >= 1e-3
    assert rtol_for_error(1.0, 4) == RTOL_CEILING
    assert rtol_for_error(1e-20, 10**6) == RTOL_FLOOR


# --- the flow studies -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["cavity", "taylor-green"])
def test_flow_study_auto_tolerance_and_timings(tmp_path_factory, name):
    rows, out = _study(tmp_path_factory, name)
    assert (out / "error_vs_time.png").stat().st_size > 10_000
    ok = [r for r in rows if r["status"] == "ok"]
    assert {r["laplacian"] for r in ok} >= {"consistent"}
    for r in ok:
        assert r["wall_per_sim_s"] > 0 and r["steps"] > 0 and r["error"] > 0
        parts = sum(r[f"{k}_s"] for k in STAGES)
        # (abs: a few ms of a quick run fall between the step's clock and its stages')
        assert parts + r["tolerance_s"] == pytest.approx(r["wall_s"], rel=0.05, abs=0.01)
    by = {(r["nx"], r["laplacian"], r["rtol"]): r for r in ok}
    pairs = [(by[k], by[(*k[:2], "1e-08")]) for k in by if (*k[:2], "1e-08") in by]
    pairs = [(a, t) for a, t in pairs if a["rtol"] == "auto"]
    assert len(pairs) >= 2
    for auto, tight in pairs:
        assert auto["error"] == pytest.approx(tight["error"], rel=0.05)
        assert auto["rtol_value"] > tight["rtol_value"]
        assert auto["iterations_mean"] < tight["iterations_mean"]
    text = (out / "results.md").read_text()
    assert "## Conclusions" in text and "qmr+amg auto against qmr+amg 1e-8" in text
