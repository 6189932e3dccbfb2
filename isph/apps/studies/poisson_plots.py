"""The plots of ``isph study poisson`` (PNG, from the rows of ``runs.csv``).

``error_vs_time.png`` (resolution sweep, Pareto front), ``convergence_order.png``,
``iterations_vs_n.png`` and ``time_vs_n.png`` (solvers sweep, one panel per
method and Laplacian, one line per preconditioner), ``tolerance.png`` (error
and time against rtol, auto starred) and ``kernels.png``.
"""

from __future__ import annotations

from pathlib import Path

from ..figures.canvas import subplots
from .plots import plot_against_n, plot_convergence, plot_error_vs_time, save_plot, style_cycle
from .records import group_by

__all__ = ["poisson_plots", "preconditioner_plot", "tolerance_plot"]


def _ok(r: dict) -> bool:
    return r.get("status") == "ok" and isinstance(r.get("error"), float) and r["error"] > 0


def _label(r: dict) -> str:
    return f"{r['laplacian']}, {r['particles']}"


def poisson_plots(rows: list[dict], out: Path) -> list[Path]:
    res = [r for r in rows if r["sweep"] == "resolution"]
    dim_title = {2: "2D", 3: "3D"}.get
    paths = [
        plot_error_vs_time(
            [{**r, "_panel": f"{r['dim']}D, {r['particles']}"} for r in res],
            out / "error_vs_time.png",
            series=lambda r: f"{_label(r)} {r['rtol']}",
            colour=lambda r: r["laplacian"],
            marker=lambda r: f"rtol {r['rtol']}",
            open_marker=lambda r: r["rtol"] == "auto",
            panel_key="_panel",
            columns=len({r["particles"] for r in res}) or None,
            title="Poisson:",
        ),
        plot_convergence(
            [r for r in res if r["rtol"] == "1e-08"],
            out / "convergence_order.png",
            colour=lambda r: r["laplacian"],
            marker=lambda r: r["particles"],
            panel_key="dim",
            panel_title=dim_title,
        ),
    ]
    solvers = [r for r in rows if r["sweep"] == "solvers" and r.get("converged") == 1]
    for quantity, name, label in (
        ("iterations", "iterations_vs_n", "iterations"),
        ("total_s", "time_vs_n", "total time [s]"),
    ):
        paths.append(
            plot_against_n(
                solvers,
                out / f"{name}.png",
                quantity=quantity,
                series=lambda r: r["preconditioner"],
                linestyle=lambda r: "-" if r["dim"] == 2 else "--",
                linestyle_label={"-": "2D", "--": "3D"}.get,
                panel=lambda r: f"{r['method']}, {r['laplacian']}",
                ylabel=label,
                columns=4,
            )
        )
    paths.append(preconditioner_plot(solvers, out / "preconditioners.png"))
    tol = [r for r in rows if r["sweep"] == "tolerance" and _ok(r)]
    for r in tol:
        r["error_ratio"] = r["error"] / (r.get("error_direct") or r["error"])
    paths.append(tolerance_plot(tol, out / "tolerance.png"))
    kern = [r for r in rows if r["sweep"] == "kernels"]
    paths.append(
        plot_error_vs_time(
            kern,
            out / "kernels.png",
            series=lambda r: f"{r['kernel']} {r['laplacian']}",
            colour=lambda r: r["kernel"],
            marker=lambda r: r["laplacian"],
            title="kernels, 2D jittered, rtol 1e-8",
        )
    )
    return paths


def preconditioner_plot(solvers: list[dict], path: Path, method: str = "qmr") -> Path:
    """Iterations of `method` and total time of each preconditioner's fastest method,
    against n (solid: consistent, dashed: brookshaw; one panel per dim and quantity)."""
    best: dict[tuple, dict] = {}
    for r in solvers:
        key = (r["dim"], r["m"], r["laplacian"], r["preconditioner"])
        if key not in best or r["total_s"] < best[key]["total_s"]:
            best[key] = r
    iterations = [
        {**r, "value": r["iterations"], "_panel": f"{r['dim']}D: iterations ({method})"}
        for r in solvers
        if r["method"] == method
    ]
    times = [
        {**r, "value": r["total_s"], "_panel": f"{r['dim']}D: total time [s], fastest method"}
        for r in best.values()
    ]
    rows = sorted(iterations, key=lambda r: r["dim"]) + sorted(times, key=lambda r: r["dim"])
    return plot_against_n(
        rows,
        path,
        quantity="value",
        series=lambda r: r["preconditioner"],
        linestyle=lambda r: "-" if r["laplacian"] == "consistent" else "--",
        linestyle_label={"-": "consistent", "--": "brookshaw"}.get,
        panel=lambda r: r["_panel"],
        ylabel=lambda key: key.split(": ")[1].split(",")[0].split(" (")[0],
        columns=2,
    )


def tolerance_plot(rows: list[dict], path: Path) -> Path:
    fig, (a, b) = subplots(1, 2, size=(13, 5))
    groups = group_by(rows, "dim", "m", "problem", "particles", "laplacian")
    styles = style_cycle(list(groups))
    for key, group in groups.items():
        c, m = styles[key]
        fixed = sorted((r for r in group if r["rtol"] != "auto"), key=lambda r: r["rtol_value"])
        auto = [r for r in group if r["rtol"] == "auto"]
        ref = next((r["total_s"] for r in fixed if r["rtol"] == "1e-08"), None)
        label = f"{key[0]}D m={key[1]} {key[2]} {key[3]} {key[4]}"
        a.plot(
            [r["rtol_value"] for r in fixed],
            [r["error_ratio"] for r in fixed],
            "-",
            color=c,
            marker=m,
            ms=4,
            label=label,
        )
        a.plot(
            [r["rtol_value"] for r in auto],
            [r["error_ratio"] for r in auto],
            "*",
            color=c,
            ms=14,
            mec="k",
        )
        if ref:
            b.plot(
                [r["rtol_value"] for r in fixed],
                [r["total_s"] / ref for r in fixed],
                "-",
                color=c,
                marker=m,
                ms=4,
            )
            b.plot(
                [r["rtol_value"] for r in auto],
                [r["total_s"] / ref for r in auto],
                "*",
                color=c,
                ms=14,
                mec="k",
            )
    a.set(
        xscale="log",
        yscale="log",
        xlabel="rtol",
        ylim=(0.9, None),
        ylabel="error / error of the direct solve",
        title="accuracy lost (stars: rtol auto)",
    )
    b.set(
        xscale="log",
        xlabel="rtol",
        ylabel="total time / time at rtol 1e-8",
        title="time (stars: rtol auto)",
    )
    for ax in (a, b):
        ax.grid(alpha=0.3, which="both")
    if groups:
        a.legend(fontsize=7)
    return save_plot(fig, path)
