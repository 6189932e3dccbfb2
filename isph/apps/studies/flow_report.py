"""The report of ``isph study cavity`` / ``isph study taylor-green``: results.md and plots.

``results.md`` opens with the conclusions (error against cost per resolution,
the Laplacians at equal error, each solver preset and rtol = auto against
1e-8, the Pareto front), then compact tables; every run is in ``runs.csv``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .plots import plot_against_n, plot_convergence, plot_error_vs_time
from .records import group_by, markdown_table, pareto_front, ratio_stats

__all__ = ["flow_summary_lines", "preset_pairs", "write_flow_report"]

TITLES = {
    "cavity": (
        "lid-driven cavity, Re 100",
        "RMS error vs the grid-converged solution (u and v; Ghia et al. 1982 beside)",
    ),
    "taylor-green": ("Taylor-Green vortex, Re 100", "L1 velocity error vs analytic, t end"),
}
BASE = "qmr+amg 1e-8"
NOISE_S = 1.0  # time ratios only of runs whose reference takes at least 1 s of wall time
FMT = {
    "error": ".3e",
    "rms_u_vs_converged": ".3e",
    "rms_v_vs_converged": ".3e",
    "rms_u_vs_ghia": ".3e",
    "rms_v_vs_ghia": ".3e",
    "decay_rate_error": ".2e",
    "wall_per_sim_s": ".2f",
    "wall_s": ".1f",
    "iterations_mean": ".1f",
    "rtol_value": ".1e",
    "observed_order": ".2f",
    "solve_share": ".2f",
    "time_ratio": ".2f",
    "error_ratio": ".4f",
    "iterations_ratio": ".2f",
    "error_ratio_median": ".4f",
    "error_ratio_max": ".4f",
    "time_ratio_median": ".2f",
    "time_ratio_min": ".2f",
    "time_ratio_max": ".2f",
    "solve_ratio": ".2f",
    "solve_ratio_median": ".2f",
    "solve_ratio_max": ".2f",
    "iterations_ratio_median": ".2f",
    "max_div_u": ".2e",
}


def _ok(r: dict) -> bool:
    e = r.get("error")
    return r.get("status") == "ok" and isinstance(e, float) and math.isfinite(e) and e > 0


def _reference(r: dict) -> str:
    """The preset an auto or looser run is compared with: its own method and
    preconditioner at 1e-8 when the study has it, else BASE."""
    return f"{r['method']}+{r['preconditioner']} 1e-8"


def _solve_s(r: dict) -> float:
    return r["solve_s"] + (r.get("tolerance_s") or 0.0)


def preset_pairs(rows: list[dict]) -> list[dict]:
    """Every run beside the same (nx, laplacian) at its reference preset
    (:func:`_reference`, falling back to BASE): error, time and iteration ratios."""
    out = []
    for (nx, lap), group in group_by([r for r in rows if _ok(r)], "nx", "laplacian").items():
        by = {r["preset"]: r for r in group}
        for r in group:
            ref = by.get(_reference(r)) if r["rtol"] != "1e-08" else by.get(BASE)
            if ref is None or ref is r:
                continue
            out.append(
                {
                    "nx": nx,
                    "n": r["n"],
                    "laplacian": lap,
                    "preset": r["preset"],
                    "against": ref["preset"],
                    "rtol_value": r["rtol_value"],
                    "error": r["error"],
                    "error_ratio": r["error"] / ref["error"],
                    "iterations_ratio": r["iterations_mean"] / max(ref["iterations_mean"], 1e-300),
                    "wall_s": ref["wall_s"],
                    "time_ratio": r["wall_per_sim_s"] / ref["wall_per_sim_s"],
                    # what the solver settings change: the solve (+ the auto estimate)
                    "solve_ratio": _solve_s(r) / max(_solve_s(ref), 1e-300),
                }
            )
    return out


def preset_summary(pairs: list[dict]) -> list[dict]:
    """Per preset and Laplacian: median and extreme ratios against its reference
    (time ratios over pairs whose reference takes >= NOISE_S of wall time)."""
    out = []
    keys = ("preset", "against", "laplacian")
    for values, group in group_by(pairs, *keys).items():
        timed = [p for p in group if p["wall_s"] >= NOISE_S] or group
        out.append({**dict(zip(keys, values, strict=True)), **ratio_stats(group, timed)})
    return out


def resolution_rows(rows: list[dict], preset: str = BASE) -> list[dict]:
    """The runs of `preset` by Laplacian and nx, with the solve's share of the wall time."""
    out = []
    for r in sorted(
        (r for r in rows if r["preset"] == preset), key=lambda r: (r["laplacian"], r["nx"])
    ):
        share = r["solve_s"] / r["wall_s"] if r.get("wall_s") else None
        out.append({**r, "solve_share": share})
    return out


def _cost_exponent(group: list[dict]) -> float | None:
    pts = [(r["n"], r["wall_per_sim_s"]) for r in group if _ok(r)]
    if len(pts) < 2:
        return None
    n, c = np.log(np.array(pts, dtype=float)).T
    return float(np.polyfit(n, c, 1)[0])


def resolution_lines(rows: list[dict]) -> list[str]:
    lines = []
    base = [r for r in rows if r["preset"] == BASE]
    for (lap,), group in group_by(base, "laplacian").items():
        good = sorted((r for r in group if _ok(r)), key=lambda r: r["nx"])
        if not good:
            continue
        steps = ", ".join(
            f"nx {r['nx']}: {r['error']:.2e} at {r['wall_per_sim_s']:.2f} s" for r in good
        )
        best = min(good, key=lambda r: r["error"])
        text = f"{lap}, {BASE}, error at wall time per simulated second: {steps}"
        finer = [r for r in good if r["nx"] > best["nx"]]
        if finer:
            text += (
                f"; the error stops falling at nx = {best['nx']}: finer runs cost x"
                f"{finer[-1]['wall_per_sim_s'] / best['wall_per_sim_s']:.0f} more for "
                f"x{finer[-1]['error'] / best['error']:.2f} the error"
            )
        exponent = _cost_exponent(good)
        if exponent is not None:
            text += f"; cost ~ n^{exponent:.2f}"
        lines.append(text + ".")
        broken = [r for r in group if r["status"] != "ok"]
        if broken:
            lines.append(f"{lap}: " + "; ".join(f"nx {r['nx']} {r['status']}" for r in broken))
    return lines


def laplacian_lines(rows: list[dict]) -> list[str]:
    """At equal error: for each Laplacian's best run, the cheapest run of the other
    Laplacian that is as accurate (or that there is none)."""
    good = [r for r in rows if _ok(r) and r["preset"] == BASE]
    by = {k[0]: g for k, g in group_by(good, "laplacian").items()}
    lines = []
    for lap, group in by.items():
        best = min(group, key=lambda r: r["error"])
        head = f"{lap}'s best error {best['error']:.2e} (nx {best['nx']}, "
        head += f"{best['wall_per_sim_s']:.2f} s)"
        for other, others in by.items():
            if other == lap:
                continue
            matches = [r for r in others if r["error"] <= best["error"]]
            if not matches:
                o_best = min(others, key=lambda r: r["error"])
                lines.append(
                    f"{other} never reaches {head}; its best is {o_best['error']:.2e} "
                    f"(nx {o_best['nx']}, {o_best['wall_per_sim_s']:.2f} s)."
                )
                continue
            m = min(matches, key=lambda r: r["wall_per_sim_s"])
            speed = best["wall_per_sim_s"] / m["wall_per_sim_s"]
            lines.append(
                f"{other} reaches {head} at nx {m['nx']} in {m['wall_per_sim_s']:.2f} s "
                f"(x{speed:.1f} {'faster' if speed >= 1 else 'the time'} at equal error)."
            )
    return lines


def preset_lines(rows: list[dict]) -> list[str]:
    lines = []
    for s in preset_summary(preset_pairs(rows)):
        lines.append(
            f"{s['preset']} against {s['against']}, {s['laplacian']} ({s['pairs']} runs): error x"
            f"{s['error_ratio_median']:.4f} median (max x{s['error_ratio_max']:.4f}), "
            f"iterations x{s['iterations_ratio_median']:.2f}, wall time x"
            f"{s['time_ratio_median']:.2f} median (x{s['time_ratio_min']:.2f}-"
            f"{s['time_ratio_max']:.2f} over the {s['timed_pairs']} runs of >= {NOISE_S:.0f} s; "
            f"{s['slower']} slower), solve stage x{s['solve_ratio_median']:.2f} median (max x"
            f"{s['solve_ratio_max']:.2f})."
        )
    return lines


def front_line(rows: list[dict]) -> str | None:
    good = [r for r in rows if _ok(r)]
    idx = pareto_front([r["wall_per_sim_s"] for r in good], [r["error"] for r in good])
    if not idx.size:
        return None
    front = [good[i] for i in idx]
    return (
        "Pareto front (error against wall time per simulated second): "
        + "; ".join(
            f"nx {r['nx']} {r['laplacian']} {r['preset']} "
            f"({r['error']:.2e}, {r['wall_per_sim_s']:.2f} s)"
            for r in front
        )
        + "."
    )


def flow_summary_lines(rows: list[dict]) -> list[str]:
    """The conclusions (the head of results.md, also printed at the end of the study)."""
    lines = [*resolution_lines(rows), *laplacian_lines(rows), *preset_lines(rows)]
    front = front_line(rows)
    if front:
        lines.append(front)
    for r in rows:
        if r.get("status") != "ok":
            lines.append(
                f"nx={r['nx']} {r['laplacian']} {r['preset']}: {r['status']} {r['message']}"
            )
    return lines


def _plots(case: str, good: list[dict], out: Path) -> list[Path]:
    title, err_label = TITLES[case]
    return [
        plot_error_vs_time(
            good,
            out / "error_vs_time.png",
            series=lambda r: f"{r['laplacian']} {r['preset']}",
            colour=lambda r: r["preset"],
            marker=lambda r: r["laplacian"],
            cost="wall_per_sim_s",
            order="nx",
            xlabel="wall time per simulated second [s]",
            ylabel=err_label,
            title=title,
            open_marker=lambda r: r["laplacian"] == "morris",
        ),
        plot_convergence(
            good,
            out / "convergence_order.png",
            colour=lambda r: r["preset"],
            marker=lambda r: r["laplacian"],
            slope=1.0,
            xlabel="dx",
        ),
        plot_against_n(
            good,
            out / "iterations_vs_n.png",
            quantity="iterations_mean",
            series=lambda r: r["preset"],
            panel=lambda r: f"{title}: {r['laplacian']}",
            ylabel="mean iterations per step",
            columns=2,
        ),
    ]


RESOLUTION_COLUMNS = ("laplacian", "nx", "n", "status", "steps", "error")
RESOLUTION_TAIL = ("observed_order", "wall_per_sim_s", "iterations_mean", "solve_share",
                   "max_div_u")  # fmt: skip
SUMMARY_COLUMNS = ("preset", "against", "laplacian", "pairs", "error_ratio_median",
                   "error_ratio_max", "iterations_ratio_median", "timed_pairs",
                   "time_ratio_median", "time_ratio_min", "time_ratio_max", "slower",
                   "solve_ratio_median", "solve_ratio_max")  # fmt: skip
PAIR_COLUMNS = ("laplacian", "nx", "n", "preset", "against", "rtol_value", "error",
                "error_ratio", "iterations_ratio", "time_ratio", "solve_ratio")  # fmt: skip
FRONT_COLUMNS = ("nx", "n", "laplacian", "preset", "rtol_value", "error", "wall_per_sim_s",
                 "iterations_mean")  # fmt: skip


def write_flow_report(case: str, rows: list[dict], out: Path) -> list[Path]:
    """Write ``results.md`` and the plots into `out`; return the plot paths."""
    title, err_label = TITLES[case]
    good = [r for r in rows if _ok(r)]
    paths = _plots(case, good, out)
    extra = (
        ("rms_u_vs_converged", "rms_v_vs_converged", "rms_u_vs_ghia", "rms_v_vs_ghia")
        if case == "cavity" else ("decay_rate_error",)
    )  # fmt: skip
    t_end = f" to t = {rows[0]['t_end']:g}" if rows else ""
    text = f"# isph study {case}: {title}\n\nerror: {err_label}; cost: wall time per "
    text += f"simulated second{t_end}.\n\n## Conclusions\n\n"
    text += "".join(f"- {s}\n" for s in flow_summary_lines(rows))
    text += (
        f"\nTime ratios are over runs whose reference takes >= {NOISE_S:.0f} s of wall time; "
        "the other stages (neighbours, assembly, rest) do the same work whatever the solver "
        "settings, so the solve stage (+ the auto estimate) shows what the settings change "
        "without the machine's noise.  Every run "
        f"({len(rows)}) is in `runs.csv`.\n\n"
    )
    text += f"## Error and cost per resolution ({BASE})\n\n"
    cols = [*RESOLUTION_COLUMNS, *extra, *RESOLUTION_TAIL]
    text += markdown_table(resolution_rows(rows), cols, FMT)
    pairs = preset_pairs(rows)
    if pairs:
        text += "\n## Solver presets (medians)\n\n"
        text += markdown_table(preset_summary(pairs), SUMMARY_COLUMNS, FMT)
        text += "\n## Solver presets per run\n\n" + markdown_table(pairs, PAIR_COLUMNS, FMT)
    idx = pareto_front([r["wall_per_sim_s"] for r in good], [r["error"] for r in good])
    text += "\n## Pareto front (error against wall time per simulated second)\n\n"
    text += markdown_table([good[i] for i in idx], FRONT_COLUMNS, FMT)
    (out / "results.md").write_text(text, encoding="utf-8")
    return paths
