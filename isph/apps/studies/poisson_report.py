"""The report of ``isph study poisson``: ``results.md`` and the PNG plots.

``results.md`` opens with the conclusions (which preconditioner wins at which
n, when the consistent Laplacian pays for itself, which tolerance is enough,
rtol = auto against 1e-8), then compact tables; every run is in ``runs.csv``
only.  The numbers come from :mod:`isph.apps.studies.poisson_findings`, so the
quick and the full study are reported by the same code.
"""

from __future__ import annotations

import math
import statistics
from collections import Counter
from pathlib import Path

from .poisson import SERIES
from .poisson_findings import (
    NOISE_S,
    TIE,
    auto_pairs,
    convergence_orders,
    iteration_growth,
    laplacian_payoff,
    loosest_rtols,
    pareto_fronts,
    preconditioner_ranking,
    ratio_summary,
    winners_from,
)
from .poisson_plots import poisson_plots
from .records import add_orders, group_by, markdown_table

__all__ = ["summary_lines", "write_poisson_report"]

E = ".2e"
FMT = {
    "error": E,
    "error_direct": E,
    "error_coarsest": E,
    "error_finest": E,
    "consistent_error": E,
    "estimated_error": E,
    "rtol_value": ".1e",
    "loosest": ".0e",
    "auto_rtol": ".1e",
    "order": ".2f",
    "order_finest": ".2f",
    "order_fit": ".2f",
    "exponent": ".2f",
    "total_s": ".3f",
    "consistent_s": ".3f",
    "margin": ".2f",
    "speedup": ".1f",
    "cost_same_n": ".2f",
    "loosest_over_error": ".3f",
    "loosest_time_ratio": ".2f",
    "auto_error_ratio": ".4f",
    "auto_time_ratio": ".2f",
    "error_ratio_median": ".4f",
    "error_ratio_max": ".4f",
    "iterations_ratio_median": ".2f",
    "time_ratio_median": ".2f",
    "time_ratio_min": ".2f",
    "time_ratio_max": ".2f",
    "solve_ratio_median": ".2f",
    **{f"{pc}_ms": ".1f" for pc in ("none", "jacobi", "ilu", "ic", "amg")},
}
PCS = ("none", "jacobi", "ilu", "ic", "amg")
DISORDERED = ("jittered", "random")
#: an observed order below this at the finest level is reported as a stall
STALL_ORDER = 0.5


def _range(values, fmt: str) -> str:
    values = [v for v in values if v is not None]
    lo, hi = min(values), max(values)
    return format(lo, fmt) if format(lo, fmt) == format(hi, fmt) else f"{lo:{fmt}}-{hi:{fmt}}"


def preconditioner_lines(rows: list[dict]) -> list[str]:
    ranking = preconditioner_ranking(rows)
    if not ranking:
        return [f"preconditioners: no solve took {1e3 * NOISE_S:.0f} ms or more (all noise)"]
    lines = []
    for dim, wins in group_by(winners_from(ranking), "dim").items():
        parts = [
            f"{w['laplacian']}: **{w['fastest']}** {w['total_s']:.2f} s "
            f"({w['runner_up']} x{w['margin']:.2f}); {w['preconditioner']} fastest or within "
            f"{100 * (TIE - 1):.0f} % from n = {w['since_n']}"
            for w in wins
        ]
        lines.append(
            f"Fastest preconditioner, {dim[0]}D, largest n = {wins[0]['n']}: " + "; ".join(parts)
        )
    slowest = Counter()
    ratios = []
    for r in ranking:
        times = {pc: r[f"{pc}_ms"] for pc in PCS if r.get(f"{pc}_ms") is not None}
        worst = max(times, key=times.get)
        slowest[worst] += 1
        ratios.append(times[worst] / (1e3 * r["total_s"]))
    pc, k = slowest.most_common(1)[0]
    lines.append(
        f"Slowest preconditioner: {pc} at {k} of {len(ranking)} timed levels (n where the "
        f"fastest solve takes >= {1e3 * NOISE_S:.0f} ms), x{_range(ratios, '.1f')} the fastest."
    )
    return lines


def convergence_verb(orders: list[float]) -> str:
    """"stall at" when every finest-level order is below :data:`STALL_ORDER`, else
    "reach"."""
    return "stall at" if max(orders) < STALL_ORDER else "reach"


def accuracy_gain(radial_error: float, consistent_error: float) -> str:
    """What the consistent Laplacian's finest error says against the radial one's."""
    if consistent_error >= radial_error:
        return "the consistent Laplacian does not pay (no more accurate)"
    return f"the consistent Laplacian is x{radial_error / consistent_error:.1f} more accurate"


def tightness(tighter: list[float]) -> str:
    """How 1e-8 compares with the loosest sufficient rtol of each problem (their ratios)."""
    needed = sum(t <= 1.0 for t in tighter)
    if needed == len(tighter):
        return "1e-8 was needed in every problem"
    text = f"1e-8 is {_range([t for t in tighter if t > 1.0], ',.0f')} times tighter than needed"
    return text + (f" (needed in {needed} of {len(tighter)})" if needed else "")


def _first(rows: list[dict], **match) -> dict | None:
    """The first row with the `match`ing values, or None."""
    return next((r for r in rows if all(r.get(k) == v for k, v in match.items())), None)


def laplacian_lines(rows: list[dict]) -> list[str]:
    pay = laplacian_payoff(rows)
    orders = convergence_orders(rows)
    lines = []
    for dim, group in group_by(pay, "dim").items():
        dis = [p for p in group if p["particles"] in DISORDERED]
        if not dis:
            continue
        matched = [p for p in dis if p.get("speedup")]
        text = (
            f"Consistent Laplacian, {dim[0]}D, jittered and random particles: "
            f"brookshaw(_normalised) {convergence_verb([p['order'] for p in dis])} "
            f"{_range([p['error'] for p in dis], '.1e')} relative error at the finest level "
            f"(order there {_range([p['order'] for p in dis], '.2f')}); the consistent "
            f"Laplacian {'reaches' if matched else 'does not reach'} that error"
            + ("" if matched else " at any n of the study")
        )
        if matched:
            text += (
                f" at n = {_range([p['consistent_n'] for p in matched], 'd')} in "
                f"{_range([p['consistent_s'] for p in matched], '.3f')} s against their "
                f"{_range([p['total_s'] for p in matched], '.2f')} s at n = "
                f"{_range([p['n'] for p in matched], 'd')}: x"
                f"{_range([p['speedup'] for p in matched], '.0f')} faster at equal error"
            )
        same = [p["cost_same_n"] for p in dis if p.get("cost_same_n")]
        if same:
            text += f"; at the same n it costs x{statistics.median(same):.2f} (median)"
        lines.append(text + ".")
        full = _first(group, particles="lattice-full", laplacian="brookshaw_normalised")
        cons = _first(orders, dim=dim[0], particles="lattice-full", laplacian="consistent")
        if full is not None and cons is not None:
            lines.append(
                f"On a full-support lattice ({dim[0]}D) "
                f"{accuracy_gain(full['error'], cons['error_finest'])}: brookshaw_normalised "
                f"converges at order {full['order']:.2f} to {full['error']:.2e}, the consistent "
                f"Laplacian to {cons['error_finest']:.2e}."
            )
    return lines


def tolerance_lines(rows: list[dict]) -> list[str]:
    loose = [t for t in loosest_rtols(rows) if t.get("loosest")]
    if not loose:
        return []
    k = min(t["loosest_over_error"] for t in loose)
    tighter = [t["loosest"] / 1e-8 for t in loose]
    times = [t["loosest_time_ratio"] for t in loose if t.get("loosest_time_ratio")] or [math.nan]
    lines = [
        f"Tolerance: rtol <= {k:.3f} x the discretisation error kept the error within 2 % of "
        f"the direct solve in all {len(loose)} problems (the loosest that did: "
        f"{_range([t['loosest'] for t in loose], '.0e')}); {tightness(tighter)}, and the "
        f"loosest sufficient rtol took x{statistics.median(times):.2f} (median) the total "
        "time of 1e-8."
    ]
    autos = [t["loosest"] / t["auto_rtol"] for t in loose if t.get("auto_rtol")]
    if autos:
        lines.append(
            f"rtol = auto chose {_range(autos, '.1f')} times tighter than the loosest "
            f"sufficient rtol (safe, so it saves less than the best fixed choice), error x"
            f"{_range([t['auto_error_ratio'] for t in loose], '.3f')} the direct solve's."
        )
    return lines


def auto_lines(rows: list[dict]) -> list[str]:
    pairs = auto_pairs(rows)
    if not pairs:
        return []
    s = ratio_summary(pairs, group=None)[0]
    text = (
        f"rtol = auto against 1e-8 over {s['pairs']} pairs: error ratio median "
        f"{s['error_ratio_median']:.4f} (max {s['error_ratio_max']:.4f}), iterations x"
        f"{s['iterations_ratio_median']:.2f}"
    )
    if s["timed_pairs"]:
        timed = [p for p in pairs if p["total_s"] >= NOISE_S]
        stage = statistics.median(p["stage_ratio"] for p in timed)
        share = statistics.median(p["estimate_share"] for p in timed)
        text += (
            f"; over the {s['timed_pairs']} pairs taking >= {1e3 * NOISE_S:.0f} ms: total time "
            f"x{s['time_ratio_median']:.2f} median (x{s['time_ratio_min']:.2f}-"
            f"{s['time_ratio_max']:.2f}; {s['slower']} slower); preconditioner + solve "
            f"x{stage:.2f}, but the estimate (its own neighbour search) takes "
            f"{100 * share:.0f} % of auto's total, so with it x{s['solve_ratio_median']:.2f}"
        )
    return [text + "."]


def summary_lines(rows: list[dict]) -> list[str]:
    """The conclusions (the head of results.md, also printed at the end of the study)."""
    return [
        *preconditioner_lines(rows),
        *laplacian_lines(rows),
        *tolerance_lines(rows),
        *auto_lines(rows),
    ]


def _section(title: str, rows: list[dict], cols: list[str], note: str = "") -> str:
    if not rows:
        return ""
    note = f"{note}\n\n" if note else ""
    return f"## {title}\n\n{note}{markdown_table(rows, cols, FMT)}\n"


def _iteration_sections(rows: list[dict]) -> str:
    text = ""
    for dim, group in group_by(iteration_growth(rows), "dim").items():
        ns = sorted({int(k[2:]) for r in group for k in r if k.startswith("n=")})
        text += _section(
            f"Iterations against n, {dim[0]}D (QMR)",
            group,
            ["laplacian", "preconditioner", *(f"n={n}" for n in ns), "exponent"],
            "exponent: a in iterations ~ n^a (least squares); ic is refused on the "
            "non-symmetric consistent matrix.",
        )
    return text


def write_poisson_report(rows: list[dict], out: Path) -> list[Path]:
    """Write ``results.md`` and the plots into `out`; return the plot paths."""
    add_orders(rows, SERIES)  # (again: a runs.csv of a study that stopped early has none)
    paths = poisson_plots(rows, out)
    counts = Counter(r["sweep"] for r in rows)
    text = "# isph study poisson\n\n## Conclusions\n\n"
    text += "".join(f"- {s}\n" for s in summary_lines(rows))
    text += (
        f"\nTimes are single solves (neighbours + assembly + preconditioner + solve) on a "
        f"2-core machine shared with other work: runs under {1e3 * NOISE_S:.0f} ms are left out "
        f"of the timing conclusions and differences under {100 * (TIE - 1):.0f} % are ties.  "
        f"Every run ({len(rows)}: "
        + ", ".join(f"{k} {v}" for k, v in counts.items())
        + ") is in `runs.csv`.\n\n"
    )
    text += _section(
        "Fastest preconditioner per n",
        preconditioner_ranking(rows),
        [
            "dim",
            "n",
            "laplacian",
            "fastest",
            "total_s",
            "runner_up",
            "margin",
            *(f"{pc}_ms" for pc in PCS),
        ],
        "Solvers sweep (jittered particles, Dirichlet box, rtol 1e-8): the total time of each "
        "preconditioner with its fastest method, in ms; margin = runner-up / fastest.",
    )
    text += _iteration_sections(rows)
    text += _section(
        "Convergence orders",
        convergence_orders(rows),
        [
            "dim",
            "particles",
            "laplacian",
            "levels",
            "n_max",
            "error_coarsest",
            "error_finest",
            "order_finest",
            "order_fit",
        ],
        "Resolution sweep, rtol 1e-8: order_finest between the two finest levels, "
        "order_fit over all levels (error ~ dx^p).",
    )
    text += _section(
        "Consistent against radial Laplacians at equal error",
        laplacian_payoff(rows),
        [
            "dim",
            "particles",
            "laplacian",
            "n",
            "error",
            "order",
            "total_s",
            "consistent_n",
            "consistent_error",
            "consistent_s",
            "speedup",
            "cost_same_n",
        ],
        "The finest run of each radial Laplacian against the cheapest consistent run at "
        "least as accurate (speedup = time of the radial run / time of that consistent run); "
        f"cost_same_n: consistent / radial time at the same n (median, runs >= "
        f"{1e3 * NOISE_S:.0f} ms).",
    )
    text += _section(
        "Pareto front per particle set",
        pareto_fronts(rows),
        ["dim", "particles", "n", "laplacian", "rtol", "error", "iterations", "total_s"],
        "Resolution sweep: the runs no other run on the same particles beats in both error "
        "and time (a point less than 5 % more accurate than the cheaper one before it is "
        "left out).",
    )
    text += _section(
        "Loosest tolerance within 2 % of the direct solve's error",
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
            "loosest_time_ratio",
            "auto_rtol",
            "auto_error_ratio",
            "auto_time_ratio",
        ],
        "Tolerance sweep (rtol 1e-2 ... 1e-10 and auto); time ratios against rtol 1e-8.",
    )
    pairs = auto_pairs(rows)
    if pairs:
        text += _section(
            "rtol = auto against 1e-8",
            ratio_summary(pairs),
            [
                "runs",
                "pairs",
                "error_ratio_median",
                "error_ratio_max",
                "iterations_ratio_median",
                "timed_pairs",
                "time_ratio_median",
                "time_ratio_min",
                "time_ratio_max",
                "solve_ratio_median",
                "slower",
            ],
            "Pairs of runs that differ only in rtol; time ratios over pairs whose 1e-8 run "
            f"takes >= {1e3 * NOISE_S:.0f} ms; solve = preconditioner + solve + the estimate.",
        )
    (out / "results.md").write_text(text, encoding="utf-8")
    return paths
