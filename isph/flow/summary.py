"""The end summary of a run: what it did, cost and measured (JSON and one screen).

:func:`run_summary` gathers the simulation's own summary, the driver's status and
output and the case's validation; :func:`write_summary` writes it as
``summary.json``; :func:`format_summary` prints it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..io import atomic_write_text
from .simulation import Simulation

if TYPE_CHECKING:
    from .driver import Driver

__all__ = ["format_summary", "run_summary", "write_summary"]


def _resolved_rtol(sol: Mapping) -> str:
    """ " = 3.2e-05" after an "auto" rtol (the median solved to), else ""."""
    used = sol.get("rtol_used")
    return f" = {used['median']:.2g}" if used and sol.get("rtol") == "auto" else ""


def run_summary(
    sim: Simulation,
    driver: Driver | None = None,
    validation: Mapping[str, Any] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """sim.summary() plus the run's status, output and validation errors (JSON-able)."""
    s = sim.summary()
    if driver is not None:
        out = driver.output
        s.update(
            status=driver.status,
            message=driver.message,
            t_start=driver.t_start,
            t_end=driver.t_end,
            elapsed_s=driver.elapsed,
            retried_steps=list(driver.retried_steps),
            output=None
            if out is None
            else {
                "directory": str(out.directory),
                "pvd": str(out.pvd_path) if out.pvd_path else None,
                "frames": len(out.frame_times),
                "checkpoint": str(out.last_checkpoint) if out.last_checkpoint else None,
            },
        )
    s["validation"] = dict(validation or {})
    s.update(extra)
    return json.loads(json.dumps(s, default=_json_default))


def _json_default(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def write_summary(path: str | os.PathLike[str], summary: Mapping[str, Any]) -> Path:
    """Write `summary` as indented JSON, atomically."""
    text = json.dumps(summary, indent=2, default=_json_default, allow_nan=True) + "\n"
    return atomic_write_text(path, text)


def _flat(d: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            out += _flat(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def format_summary(s: Mapping[str, Any]) -> str:
    """The one-screen end-of-run summary of :func:`run_summary`."""
    split = s.get("time_split_s", {})
    total = sum(split.values()) or 1.0
    sol = s.get("solver", {})
    kinds = ", ".join(f"{n} {k}" for k, n in s.get("particles_by_kind", {}).items() if n)
    lines = [
        f"{s.get('case')}: {s.get('status', 'done')} at t = {_fmt(s.get('t'))} "
        f"after {s.get('steps')} steps",
        f"  particles   {kinds or s.get('particles')}",
        f"  wall time   {s.get('wall_time_s', 0):.3g} s stepping"
        + (f", {s['elapsed_s']:.3g} s in all" if "elapsed_s" in s else "")
        + f"; {s.get('ms_per_step', 0):.3g} ms/step, "
        f"{s.get('us_per_particle_step', 0):.3g} us/particle-step",
        "  time split  " + "  ".join(f"{k} {100 * v / total:.0f}%" for k, v in split.items()),
        f"  solver      {sol.get('method')} + {sol.get('preconditioner')} "
        f"({sol.get('backend', 'scipy')}, {sol.get('weights')} weights, rtol {sol.get('rtol')}"
        + _resolved_rtol(sol)
        + "): "
        "iterations mean "
        f"{sol.get('iterations_mean', 0):.1f}, max {sol.get('iterations_max')}; "
        f"{sol.get('unconverged_steps', 0)} unconverged, "
        f"{len(s.get('retried_steps', []))} retried with the fallback"
        + "".join(f"; {n} fell back to {link}" for link, n in sol.get("fallbacks", {}).items()),
        f"  max div u   {s.get('max_div_u', 0):.3g}",
        f"  effects     {', '.join(s.get('active_effects', [])) or '(none)'}",
    ]
    out = s.get("output")
    if out:
        frames = f"{out['pvd']} ({out['frames']} frames)" if out.get("pvd") else "no frames"
        lines.append(f"  output      {frames}; checkpoint {out.get('checkpoint')}")
    validation = _flat(s.get("validation", {}))
    for i, (k, v) in enumerate(validation):
        lines.append(f"  {'validation' if i == 0 else '':<10}  {k} = {_fmt(v)}")
    if s.get("message"):
        lines.append(f"  stopped     {s['message']}")
    return "\n".join(lines)
