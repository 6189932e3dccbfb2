"""The report of ``isph study poisson``: ``results.md`` and the PNG plots.

The summaries are computed from the rows, so the same code reports the quick
and the full study:

* auto against 1e-8 (pairs of runs that differ only in rtol): error ratio and
  time ratio;
* the fastest method x preconditioner at each n;
* the Pareto front of error against total time;
* per fixed discretisation, the loosest rtol within 2 % of the converged error.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from .poisson import SERIES
from .poisson_plots import poisson_plots
from .records import add_orders, group_by, markdown_table, pareto_front

__all__ = ["auto_pairs", "fastest_solvers", "loosest_rtols", "write_poisson_report"]

E = ".2e"
T = ".3f"
FMT = {
    "error": E,
    "error_direct": E,
    "solution_diff": E,
    "residual": E,
    "estimated_error": E,
    "rtol_value": ".1e",
    "observed_order": ".2f",
    "total_s": T,
    "solve_s": T,
    "assembly_s": T,
    "neighbours_s": T,
    "preconditioner_s": T,
    "tolerance_s": T,
    "other_s": T,
    "error_ratio": ".3f",
    "time_ratio": ".2f",
    "h_factor": ".2g",
}
KEY = (
    "sweep",
    "dim",
    "m",
    "problem",
    "particles",
    "kernel",
    "laplacian",
    "method",
    "preconditioner",
)


def _ok(r: dict) -> bool:
    return r.get("status") == "ok" and isinstance(r.get("error"), float) and r["error"] > 0


def auto_pairs(rows: list[dict], tight: str = "1e-08") -> list[dict]:
    """Runs at rtol=auto beside the same run at `tight`: error and time ratios."""
    out = []
    for group in group_by(rows, *KEY).values():
        by = {r["rtol"]: r for r in group}
        a, t = by.get("auto"), by.get(tight)
        if a is None or t is None or not (_ok(a) and _ok(t)):
            continue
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
                "total_s": t["total_s"],
                "total_auto_s": a["total_s"],
                "time_ratio": a["total_s"] / t["total_s"],
            }
        )
    return out


def fastest_solvers(rows: list[dict]) -> list[dict]:
    """For each (dim, n, laplacian) of the solvers sweep: the fastest converged run
    and the fastest run of each preconditioner."""
    out = []
    solver_rows = [r for r in rows if r["sweep"] == "solvers"]
    for (dim, m, lap), group in group_by(solver_rows, "dim", "m", "laplacian").items():
        done = [r for r in group if r.get("converged") == 1]
        if not done:
            continue
        best = min(done, key=lambda r: r["total_s"])
        per_pc = {}
        for r in sorted(done, key=lambda r: r["total_s"]):
            per_pc.setdefault(r["preconditioner"], r)
        out.append(
            {
                "dim": dim,
                "m": m,
                "n": best["n"],
                "laplacian": lap,
                "fastest": f"{best['method']} + {best['preconditioner']}",
                "total_s": best["total_s"],
                "iterations": best["iterations"],
                **{f"{pc}_s": r["total_s"] for pc, r in per_pc.items()},
                **{f"{pc}_best": r["method"] for pc, r in per_pc.items()},
            }
        )
    return out


def loosest_rtols(rows: list[dict], within: float = 1.02) -> list[dict]:
    """Per tolerance-sweep problem: the loosest fixed rtol whose error is within
    `within` of the direct solution's, against what auto chose."""
    out = []
    tol_rows = [r for r in rows if r["sweep"] == "tolerance" and _ok(r)]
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
        if auto is not None:
            row.update(auto_rtol=auto["rtol_value"], auto_error_ratio=auto["error"] / e_direct)
            if ref is not None:
                row["auto_time_ratio"] = auto["total_s"] / ref["total_s"]
        out.append(row)
    return out


def _section(title: str, rows: list[dict], cols: list[str], note: str = "") -> str:
    if not rows:
        return ""
    return f"## {title}\n\n{note}{markdown_table(rows, cols, FMT)}\n"


def summary_lines(rows: list[dict]) -> list[str]:
    """Headline numbers (also printed at the end of the study)."""
    lines = []
    pairs = auto_pairs(rows)
    if pairs:
        er = [p["error_ratio"] for p in pairs]
        tr = [p["time_ratio"] for p in pairs]
        it = [p["iterations_auto"] / max(p["iterations"], 1) for p in pairs]
        lines.append(
            f"rtol auto vs 1e-8 over {len(pairs)} runs: error ratio median "
            f"{statistics.median(er):.4f}, max {max(er):.4f}; iterations ratio median "
            f"{statistics.median(it):.2f}; time ratio median {statistics.median(tr):.2f} "
            f"(min {min(tr):.2f}, max {max(tr):.2f})"
        )
    for f in fastest_solvers(rows):
        lines.append(
            f"fastest {f['dim']}D n={f['n']} {f['laplacian']}: {f['fastest']} "
            f"{f['total_s']:.3f} s ({f['iterations']} it)"
        )
    for t in loosest_rtols(rows):
        lines.append(
            f"tolerance {t['dim']}D m={t['m']} {t['problem']} {t['particles']} {t['laplacian']}: "
            f"error {t['error_direct']:.2e}, loosest rtol within 2 %: "
            f"{t.get('loosest') or math.nan:.0e}; auto {t.get('auto_rtol', math.nan):.1e} "
            f"(error x{t.get('auto_error_ratio', math.nan):.3f}, "
            f"time x{t.get('auto_time_ratio', math.nan):.2f})"
        )
    return lines


def write_poisson_report(rows: list[dict], out: Path) -> list[Path]:
    """Write ``results.md`` and the plots into `out`; return the plot paths."""
    add_orders(rows, SERIES)  # (again: a runs.csv of a study that stopped early has none)
    paths = poisson_plots(rows, out)
    res = [r for r in rows if r["sweep"] == "resolution"]
    front = []
    for group in group_by([r for r in res if _ok(r)], "dim").values():
        idx = pareto_front([r["total_s"] for r in group], [r["error"] for r in group])
        front += [group[i] for i in idx]
    split = [
        "neighbours_s",
        "assembly_s",
        "preconditioner_s",
        "solve_s",
        "tolerance_s",
        "other_s",
        "total_s",
    ]
    base = ["dim", "m", "n", "particles", "laplacian"]
    text = "# isph study poisson\n\n" + "".join(f"- {s}\n" for s in summary_lines(rows)) + "\n"
    text += _section(
        "Pareto front (error against total time)",
        front,
        [*base, "rtol", "error", "iterations", "total_s"],
    )
    text += _section(
        "rtol auto against 1e-8",
        auto_pairs(rows),
        [
            "sweep",
            "dim",
            "n",
            "problem",
            "particles",
            "kernel",
            "laplacian",
            "rtol_value",
            "estimated_error",
            "error",
            "error_ratio",
            "iterations",
            "iterations_auto",
            "time_ratio",
        ],
    )
    text += _section(
        "Fastest solver per n",
        fastest_solvers(rows),
        [
            "dim",
            "n",
            "laplacian",
            "fastest",
            "total_s",
            "iterations",
            "none_s",
            "jacobi_s",
            "ilu_s",
            "ic_s",
            "amg_s",
        ],
    )
    text += _section(
        "Loosest tolerance within 2 % of the converged error",
        loosest_rtols(rows),
        [
            "dim",
            "n",
            "problem",
            "particles",
            "laplacian",
            "error_direct",
            "loosest",
            "loosest_over_error",
            "auto_rtol",
            "auto_error_ratio",
            "auto_time_ratio",
        ],
    )
    for sweep, cols in (
        (
            "resolution",
            [*base, "rtol", "rtol_value", "error", "observed_order", "iterations", *split],
        ),
        (
            "problems",
            [
                "m",
                "n",
                "problem",
                "laplacian",
                "rtol",
                "rtol_value",
                "error",
                "error_direct",
                "iterations",
                "total_s",
            ],
        ),
        (
            "solvers",
            [
                "dim",
                "n",
                "laplacian",
                "method",
                "preconditioner",
                "status",
                "iterations",
                "error",
                "solution_diff",
                *split,
            ],
        ),
        (
            "tolerance",
            [
                *base,
                "problem",
                "rtol",
                "rtol_value",
                "error",
                "error_direct",
                "iterations",
                "solve_s",
                "total_s",
            ],
        ),
        (
            "kernels",
            ["m", "n", "kernel", "laplacian", "error", "observed_order", "iterations", "total_s"],
        ),
    ):
        text += _section(f"All runs: {sweep}", [r for r in rows if r["sweep"] == sweep], cols)
    (out / "results.md").write_text(text, encoding="utf-8")
    return paths
