"""What the Poisson study's rows say: the computations behind ``results.md``.

Every function takes the rows of ``runs.csv`` and returns small tables (lists
of dicts), so the quick and the full study are summarised by the same code:

* :func:`preconditioner_ranking`: the fastest preconditioner at each n;
* :func:`laplacian_payoff`: at equal error, the consistent Laplacian against
  the radial ones;
* :func:`convergence_orders`: observed orders per Laplacian x disorder x dim;
* :func:`iteration_growth`: iterations against n per preconditioner;
* :func:`loosest_rtols`: the loosest tolerance that keeps the error;
* :func:`auto_pairs` and :func:`ratio_summary`: rtol = auto against 1e-8.

Timings are single solves on a shared machine: runs whose total time is below
:data:`NOISE_S` are left out of every timing conclusion, and a margin below
:data:`TIE` between two settings is reported as a tie.
"""

from __future__ import annotations

import math
import statistics

import numpy as np

from .poisson import SERIES
from .records import group_by, pareto_front, ratio_stats

__all__ = [
    "NOISE_S",
    "TIE",
    "auto_pairs",
    "convergence_orders",
    "iteration_growth",
    "laplacian_payoff",
    "loosest_rtols",
    "pareto_fronts",
    "preconditioner_ranking",
    "ratio_summary",
]

NOISE_S = 0.02  # below 20 ms a total time is mostly timer and scheduling noise
TIE = 1.10  # a setting within 10 % of the fastest is a tie
RADIAL = ("brookshaw", "brookshaw_normalised")
#: the settings of a run but its tolerance (runs that differ only in rtol share it)
KEY = ("m", *(k for k in SERIES if k != "rtol"))


def ok(r: dict) -> bool:
    """A converged run with a finite, positive error."""
    e = r.get("error")
    return r.get("status") == "ok" and isinstance(e, float) and math.isfinite(e) and e > 0


def _fit_exponent(x: list[float], y: list[float]) -> float | None:
    """The slope of log y against log x (least squares), None for fewer than two points."""
    if len(x) < 2 or len(set(x)) < 2:
        return None
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


# --- preconditioners -----------------------------------------------------------------


def preconditioner_ranking(rows: list[dict], min_total: float = NOISE_S) -> list[dict]:
    """Per (dim, n, laplacian) of the solvers sweep, the best total time of each
    preconditioner (with its fastest method), the winner and its margin.

    Levels whose fastest run takes less than `min_total` are left out (noise).
    """
    out = []
    solver_rows = [r for r in rows if r["sweep"] == "solvers" and r.get("converged") == 1]
    for (dim, m, lap), group in group_by(solver_rows, "dim", "m", "laplacian").items():
        best: dict[str, dict] = {}
        for r in sorted(group, key=lambda r: r["total_s"]):
            best.setdefault(r["preconditioner"], r)
        ranked = list(best.values())
        if not ranked or ranked[0]["total_s"] < min_total:
            continue
        win = ranked[0]
        row = {
            "dim": dim,
            "m": m,
            "n": win["n"],
            "laplacian": lap,
            "fastest": f"{win['preconditioner']} ({win['method']})",
            "preconditioner": win["preconditioner"],
            "total_s": win["total_s"],
            "runner_up": ranked[1]["preconditioner"] if len(ranked) > 1 else None,
            "margin": ranked[1]["total_s"] / win["total_s"] if len(ranked) > 1 else None,
        }
        row.update({f"{pc}_ms": 1e3 * r["total_s"] for pc, r in best.items()})
        out.append(row)
    return out


def winners_from(ranking: list[dict]) -> list[dict]:
    """Per (dim, laplacian): the winner at the largest n, and the smallest n from
    which it is the fastest or tied (within TIE) at every larger n."""
    out = []
    for group in group_by(ranking, "dim", "laplacian").values():
        group = sorted(group, key=lambda r: r["n"])
        top = group[-1]
        pc = top["preconditioner"]
        since = top["n"]
        for r in reversed(group):
            if r.get(f"{pc}_ms") is None or r[f"{pc}_ms"] > TIE * 1e3 * r["total_s"]:
                break
            since = r["n"]
        out.append({**top, "since_n": since, "n_levels": len(group)})
    return out


def iteration_growth(rows: list[dict], method: str = "qmr") -> list[dict]:
    """Iterations of `method` against n per (dim, laplacian, preconditioner), with
    the fitted exponent a of iterations ~ n^a."""
    out = []
    runs = [
        r
        for r in rows
        if r["sweep"] == "solvers" and r.get("converged") == 1 and r["method"] == method
    ]
    for (dim, lap, pc), group in group_by(runs, "dim", "laplacian", "preconditioner").items():
        group = sorted(group, key=lambda r: r["n"])
        row = {"dim": dim, "laplacian": lap, "preconditioner": pc, "method": method}
        row.update({f"n={r['n']}": r["iterations"] for r in group})
        row["exponent"] = _fit_exponent([r["n"] for r in group], [r["iterations"] for r in group])
        out.append(row)
    return out


# --- Laplacians and convergence -------------------------------------------------------


def _resolution(rows: list[dict], rtol: str = "1e-08") -> list[dict]:
    return [r for r in rows if r["sweep"] == "resolution" and r["rtol"] == rtol and ok(r)]


def convergence_orders(rows: list[dict]) -> list[dict]:
    """Per dim x particles x Laplacian (rtol 1e-8): errors at the coarsest and finest
    levels, the order between the two finest levels and the order fitted over all."""
    out = []
    res = _resolution(rows)
    for (dim, parts, lap), group in group_by(res, "dim", "particles", "laplacian").items():
        group = sorted(group, key=lambda r: -r["dx"])
        first, last = group[0], group[-1]
        fit = _fit_exponent([r["dx"] for r in group], [r["error"] for r in group])
        out.append(
            {
                "dim": dim,
                "particles": parts,
                "laplacian": lap,
                "levels": len(group),
                "n_max": last["n"],
                "error_coarsest": first["error"],
                "error_finest": last["error"],
                "order_finest": last.get("observed_order"),
                "order_fit": fit,
            }
        )
    return out


def laplacian_payoff(rows: list[dict]) -> list[dict]:
    """At equal error: per dim x particles and radial Laplacian L, the finest run of
    L (its error and time) against the cheapest consistent run at least as accurate.

    ``speedup`` = time of L / time of that consistent run; ``cost_same_n`` is the
    median, over levels where both take at least NOISE_S, of the consistent run's
    time over L's at the same n.
    """
    out = []
    res = _resolution(rows)
    for (dim, parts), group in group_by(res, "dim", "particles").items():
        cons = sorted(
            (r for r in group if r["laplacian"] == "consistent"), key=lambda r: r["total_s"]
        )
        for lap in RADIAL:
            radial = sorted((r for r in group if r["laplacian"] == lap), key=lambda r: r["n"])
            if not radial or not cons:
                continue
            finest = radial[-1]
            match = next((c for c in cons if c["error"] <= finest["error"]), None)
            by_m = {c["m"]: c for c in cons}
            same = [
                by_m[r["m"]]["total_s"] / r["total_s"]
                for r in radial
                if r["m"] in by_m and min(r["total_s"], by_m[r["m"]]["total_s"]) >= NOISE_S
            ]
            row = {
                "dim": dim,
                "particles": parts,
                "laplacian": lap,
                "n": finest["n"],
                "error": finest["error"],
                "total_s": finest["total_s"],
                "order": finest.get("observed_order"),
                "cost_same_n": statistics.median(same) if same else None,
            }
            if match is not None:
                row.update(
                    consistent_n=match["n"],
                    consistent_error=match["error"],
                    consistent_s=match["total_s"],
                    speedup=finest["total_s"] / match["total_s"],
                )
            out.append(row)
    return out


def pareto_fronts(rows: list[dict], gain: float = 0.95) -> list[dict]:
    """The Pareto front (error against total time) of the resolution sweep for each
    (dim, particles): which settings are worth their time for that particle set.

    A front point whose error is not below `gain` x the error of the previous
    (cheaper) point is left out: it buys less than 5 % (a tie of rtol 1e-8 and
    auto, say), which the table need not list twice.
    """
    out = []
    res = [r for r in rows if r["sweep"] == "resolution" and ok(r)]
    for _, group in group_by(res, "dim", "particles").items():
        idx = pareto_front([r["total_s"] for r in group], [r["error"] for r in group])
        last = math.inf
        for i in idx:
            if group[i]["error"] < gain * last:
                out.append(group[i])
                last = group[i]["error"]
    return out


# --- tolerances ---------------------------------------------------------------------


def auto_pairs(rows: list[dict], tight: str = "1e-08") -> list[dict]:
    """Runs at rtol=auto beside the same run at `tight`: error, time and iteration ratios.

    ``solve_ratio`` compares only what the tolerance changes: preconditioner set-up,
    solve and (for auto) the tolerance estimate; ``stage_ratio`` the same without
    the estimate, whose share of auto's total time is ``estimate_share``.
    """
    out = []
    for group in group_by(rows, *KEY).values():
        by = {r["rtol"]: r for r in group}
        a, t = by.get("auto"), by.get(tight)
        if a is None or t is None or not (ok(a) and ok(t)):
            continue

        def solve_part(r, estimate=True):
            return r["preconditioner_s"] + r["solve_s"] + estimate * (r.get("tolerance_s") or 0.0)

        out.append(
            {
                **{k: a[k] for k in KEY},
                "n": a["n"],
                "rtol_value": a["rtol_value"],
                "estimated_error": a["estimated_error"],
                "error": t["error"],
                "error_auto": a["error"],
                "error_ratio": a["error"] / t["error"],
                "iterations": t["iterations"],
                "iterations_auto": a["iterations"],
                "iterations_ratio": a["iterations"] / max(t["iterations"], 1),
                "total_s": t["total_s"],
                "total_auto_s": a["total_s"],
                "time_ratio": a["total_s"] / t["total_s"],
                "solve_ratio": solve_part(a) / solve_part(t),
                "stage_ratio": solve_part(a, False) / solve_part(t, False),  # without the estimate
                "estimate_share": (a.get("tolerance_s") or 0.0) / a["total_s"],
            }
        )
    return out


def ratio_summary(
    pairs: list[dict], group: str | None = "sweep", min_total: float = NOISE_S
) -> list[dict]:
    """Medians (and extremes) of the auto/1e-8 ratios, per `group` and over all
    pairs (the time ratios only over pairs whose 1e-8 run takes >= `min_total`)."""
    groups = group_by(pairs, group) if group else {}
    out = []
    for label, members in [*((k[0], v) for k, v in groups.items()), ("all", pairs)]:
        timed = [p for p in members if p["total_s"] >= min_total]
        out.append({"runs": label, **ratio_stats(members, timed)})
    return out if groups else out[-1:]


def loosest_rtols(rows: list[dict], within: float = 1.02) -> list[dict]:
    """Per tolerance-sweep problem: the loosest fixed rtol whose error is within
    `within` of the direct solution's, against what auto chose."""
    out = []
    tol_rows = [r for r in rows if r["sweep"] == "tolerance" and ok(r)]
    for key, group in group_by(tol_rows, "dim", "m", "problem", "particles", "laplacian").items():
        e_direct = group[0].get("error_direct") or min(r["error"] for r in group)
        fixed = sorted((r for r in group if r["rtol"] != "auto"), key=lambda r: -r["rtol_value"])
        good = [r for r in fixed if r["error"] <= within * e_direct]
        ref = next((r for r in fixed if r["rtol"] == "1e-08"), None)
        auto = next((r for r in group if r["rtol"] == "auto"), None)
        row = dict(zip(("dim", "m", "problem", "particles", "laplacian"), key, strict=True))
        row.update(
            n=group[0]["n"], error_direct=e_direct, loosest=good[0]["rtol_value"] if good else None
        )
        if good:
            row["loosest_over_error"] = good[0]["rtol_value"] / e_direct
            if ref is not None:
                row["loosest_time_ratio"] = good[0]["total_s"] / ref["total_s"]
        if auto is not None:
            row.update(auto_rtol=auto["rtol_value"], auto_error_ratio=auto["error"] / e_direct)
            if ref is not None:
                row["auto_time_ratio"] = auto["total_s"] / ref["total_s"]
        out.append(row)
    return out
