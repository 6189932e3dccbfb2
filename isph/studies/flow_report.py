"""The report of ``isph study cavity`` / ``isph study taylor-green``: results.md and plots."""

from __future__ import annotations

from pathlib import Path

from .plots import plot_against_n, plot_convergence, plot_error_vs_time
from .records import group_by, markdown_table, pareto_front

__all__ = ["flow_summary_lines", "write_flow_report"]

TITLES = {
    "cavity": ("lid-driven cavity, Re 100", "RMS error vs Ghia et al. (1982)"),
    "taylor-green": ("Taylor-Green vortex, Re 100", "L1 velocity error vs analytic, t end"),
}
FMT = {
    "error": ".3e",
    "rms_u_vs_ghia": ".3e",
    "rms_v_vs_ghia": ".3e",
    "decay_rate_error": ".2e",
    "wall_per_sim_s": ".2f",
    "wall_s": ".1f",
    "iterations_mean": ".1f",
    "rtol_value": ".1e",
    "observed_order": ".2f",
    "neighbours_s": ".1f",
    "assembly_s": ".1f",
    "solve_s": ".1f",
    "rest_s": ".1f",
    "tolerance_s": ".2f",
    "time_ratio": ".2f",
    "error_ratio": ".3f",
    "max_div_u": ".2e",
}


def _ok(r: dict) -> bool:
    return r.get("status") == "ok" and isinstance(r.get("error"), float)


def preset_pairs(rows: list[dict], base: str = "qmr+jacobi 1e-8") -> list[dict]:
    """Every run beside the same (nx, laplacian) at the `base` preset."""
    out = []
    for (nx, lap), group in group_by([r for r in rows if _ok(r)], "nx", "laplacian").items():
        ref = next((r for r in group if r["preset"] == base), None)
        if ref is None:
            continue
        for r in group:
            if r is not ref:
                out.append(
                    {
                        "nx": nx,
                        "n": r["n"],
                        "laplacian": lap,
                        "preset": r["preset"],
                        "rtol_value": r["rtol_value"],
                        "error": r["error"],
                        "error_ratio": r["error"] / ref["error"],
                        "time_ratio": r["wall_per_sim_s"] / ref["wall_per_sim_s"],
                    }
                )
    return out


def flow_summary_lines(rows: list[dict]) -> list[str]:
    lines = []
    for p in preset_pairs(rows):
        lines.append(
            f"nx={p['nx']} {p['laplacian']} {p['preset']}: error x{p['error_ratio']:.3f}, "
            f"wall time x{p['time_ratio']:.2f} against qmr+jacobi 1e-8"
        )
    bad = [r for r in rows if r.get("status") != "ok"]
    for r in bad:
        lines.append(f"nx={r['nx']} {r['laplacian']} {r['preset']}: {r['status']} {r['message']}")
    return lines


def write_flow_report(case: str, rows: list[dict], out: Path) -> list[Path]:
    title, err_label = TITLES[case]
    good = [r for r in rows if _ok(r)]
    paths = [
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
            open_marker=lambda r: r["laplacian"] == "brookshaw",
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
    idx = pareto_front([r["wall_per_sim_s"] for r in good], [r["error"] for r in good])
    extra = ["rms_u_vs_ghia", "rms_v_vs_ghia"] if case == "cavity" else ["decay_rate_error"]
    cols = [
        "nx",
        "n",
        "laplacian",
        "preset",
        "rtol_value",
        "status",
        "steps",
        "error",
        *extra,
        "observed_order",
        "wall_per_sim_s",
        "neighbours_s",
        "assembly_s",
        "solve_s",
        "rest_s",
        "tolerance_s",
        "iterations_mean",
        "max_div_u",
    ]
    text = f"# isph study {case}: {title}\n\nerror: {err_label}\n\n"
    text += "".join(f"- {s}\n" for s in flow_summary_lines(rows)) + "\n"
    text += "## Pareto front (error against wall time per simulated second)\n\n"
    text += markdown_table([good[i] for i in idx], cols, FMT) + "\n"
    text += "## Solver settings against qmr + jacobi, rtol 1e-8\n\n"
    text += markdown_table(
        preset_pairs(rows),
        ["nx", "n", "laplacian", "preset", "rtol_value", "error", "error_ratio", "time_ratio"],
        FMT,
    )
    text += "\n## All runs\n\n" + markdown_table(rows, [*cols, "message"], FMT)
    (out / "results.md").write_text(text, encoding="utf-8")
    return paths
