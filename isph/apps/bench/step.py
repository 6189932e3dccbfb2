"""``isph bench step``: time per step of the simulator, split by stage.

For the lid-driven cavity and the Taylor-Green vortex (the scenes of
:mod:`isph.apps.scenes`) at several resolutions: a few warm-up steps (numba compilation,
preconditioner set-up), then the median over timed steps of the time per
step, per particle-step, and of its split into neighbours, assembly, solve
and the rest (the stages of :data:`isph.flow.projection.STAGES`); the Eulerian
cavity (fixed particles) for comparison with the Lagrangian default, and a 3D
dam break.  ``--checkpoint FILE`` times the steps of a run restored from one of its
checkpoints instead (its scene from the checkpoint): a long run's flow and particle
order, which the first steps of a scene do not show.  ``--out FILE`` also writes the
table (``docs/bench/step.txt``).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ...config import one_blas_thread
from ...errors import InputError
from ...flow.projection import STAGES
from ...flow.run_output import load_simulation
from ...flow.scene import Scene
from ...flow.simulation import Simulation
from ...io.checkpoint import load_meta
from ..scenes import cavity, dam_break, taylor_green

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", default="50,100,200", help="particles across (nx), comma separated")
    p.add_argument("--steps", type=int, default=10, help="timed steps per run (median)")
    p.add_argument("--warmup", type=int, default=3, help="untimed steps first")
    p.add_argument("--max-3d", type=int, default=100,
                   help="the largest nx that also runs the 3D dam break (nx 200 is 1.25e5 "
                   "particles: minutes a step; default 100)")  # fmt: skip
    p.add_argument("--checkpoint", default=None, metavar="FILE",
                   help="time the steps of the run restored from this checkpoint (its "
                   "scene, flow and particle order) instead of the scenes at --sizes")  # fmt: skip
    p.add_argument("--against", default=None, metavar="SECTION.FIELD=VALUE",
                   help="also step the same scene with this setting changed (e.g. "
                   "projection.operator=assembled), interleaved step by step: its row, then "
                   "the scene's with the ratio of the medians")  # fmt: skip
    p.add_argument("--out", default=None, help="also write the table to this file")


def _scenes(nx: int, with_3d: bool = True) -> dict:
    scenes = {
        "cavity (eulerian)": cavity.make_scene(nx, 100.0, 1e9, frame="eulerian"),
        "cavity (lagrangian)": cavity.make_scene(nx, 100.0, 1e9),
        "taylor-green": taylor_green.make_scene(nx, 100.0, 1e9),
    }
    if with_3d:  # nx / 4 across the column: about the particles of the 2D scenes at nx / 2
        scenes["dam break (3D)"] = dam_break.make_scene(max(4, nx // 4), 1e9, dim=3)
    return scenes


def restored(path: str | Path) -> Simulation:
    """The simulation in the state of the checkpoint at `path`, of the scene it holds
    (its end time lifted: the run may have ended there)."""
    scene = Scene.from_dict(load_meta(path)["scene"])
    return load_simulation(path, replace(scene, time=replace(scene.time, t_end=math.inf)))


def bench_scene(scene: Scene, steps: int, warmup: int) -> dict:
    """:func:`bench_simulation` of a new simulation of `scene`."""
    return bench_simulation(Simulation(scene), steps, warmup)


def bench_simulation(sim: Simulation, steps: int, warmup: int) -> dict:
    """Median step time, split, iterations and dt of `steps` steps after `warmup` steps."""
    return bench_simulations([sim], steps, warmup)[0]


def bench_simulations(sims: list[Simulation], steps: int, warmup: int) -> list[dict]:
    """:func:`bench_simulation` of several simulations stepped in turn (the order
    reversed every step), so that a baseline and a candidate share the machine's
    state: their ratio of medians is the comparison to quote."""
    for _ in range(warmup):
        for sim in sims:
            sim.step()
    acc = [{"wall": [], "iterations": [], "dt": [], **{k: [] for k in STAGES}} for _ in sims]
    for k in range(steps):
        order = range(len(sims)) if k % 2 == 0 else reversed(range(len(sims)))
        for i in order:
            t0 = time.perf_counter()
            rec = sims[i].step()
            acc[i]["wall"].append(time.perf_counter() - t0)
            acc[i]["iterations"].append(rec.iterations)
            acc[i]["dt"].append(rec.dt)
            for stage in STAGES:
                acc[i][stage].append(rec.timings.get(stage, 0.0))
    out = []
    for sim, a in zip(sims, acc, strict=True):
        n = int(sim.particles.fluid.sum())
        ms = 1e3 * float(np.median(a["wall"]))
        out.append({
            "fluid_particles": n,
            "ms_per_step": ms,
            "us_per_particle_step": 1e3 * ms / n,
            "split_ms": {k: 1e3 * float(np.median(a[k])) for k in STAGES},
            "iterations": float(np.median(a["iterations"])),
            "dt": float(np.median(a["dt"])),
            "peak_mb": peak_memory_mb(),
        })  # fmt: skip
    return out


def peak_memory_mb() -> float:
    """The process's peak resident memory so far, in MB (``getrusage``)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def with_setting(scene: Scene, setting: str) -> Scene:
    """`scene` with one setting changed, ``"section.field=value"`` (e.g.
    ``projection.operator=assembled``; the value read as JSON, else as a string)."""
    key, sep, text = setting.partition("=")
    section, dot, name = key.partition(".")
    if not (sep and dot) or not hasattr(scene, section):
        raise InputError(f"--against must be SECTION.FIELD=VALUE of a scene; got {setting!r}")
    part = getattr(scene, section)
    if not hasattr(part, name):
        raise InputError(f"--against: scene.{section} has no field {name!r}")
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    return replace(scene, **{section: replace(part, **{name: value})}).check()


def run(args: argparse.Namespace) -> int:
    sizes = [int(s) for s in args.sizes.split(",") if s]
    lines: list[str] = []

    def say(line: str) -> None:
        print(line, flush=True)
        lines.append(line)

    header = (
        f"{'scene':22s} {'nx':>4s} {'fluid':>7s} {'ms/step':>9s} {'us/p-step':>9s} "
        + " ".join(f"{k:>10s}" for k in STAGES)
        + f" {'iters':>6s} {'peak MB':>8s}"
    )
    say(header)
    say("-" * len(header))

    def line(name: str, nx: int | str, r: dict, extra: str = "") -> None:
        s = r["split_ms"]
        say(
            f"{name:22s} {nx:>4} {r['fluid_particles']:7d} {r['ms_per_step']:9.1f} "
            f"{r['us_per_particle_step']:9.2f} "
            + " ".join(f"{s[k]:10.1f}" for k in STAGES)
            + f" {r['iterations']:6.0f} {r['peak_mb']:8.0f}{extra}"
        )

    def row(name: str, nx: int | str, make: Callable[[], Simulation]) -> None:
        try:  # the simulation is made here: a scene that fails to build is a row too
            sims = [make()]
            if args.against:
                base = sims[0]
                sims.insert(0, Simulation(with_setting(base.scene, args.against)))
            results = bench_simulations(sims, args.steps, args.warmup)
        except Exception as exc:  # a blow-up is a result too
            say(f"{name:22s} {nx:>4}  failed: {str(exc)[:60]}")
            return
        if args.against:
            base, new = results
            line(name, nx, base, f"  ({args.against})")
            ratio = base["ms_per_step"] / new["ms_per_step"]
            line(name, nx, new, f"  x{ratio:.2f}")
        else:
            line(name, nx, results[0])

    with one_blas_thread():
        if args.checkpoint:
            sim = restored(args.checkpoint)
            say(f"(from {args.checkpoint}: t = {sim.t:g}, step {sim.steps})")
            row(Path(args.checkpoint).parent.parent.name[:22], "-", lambda: sim)
        else:
            for nx in sizes:
                for name, scene in _scenes(nx, nx <= args.max_3d).items():
                    row(name, nx, lambda scene=scene: Simulation(scene))
    say(
        f"(times in ms per step, medians; split = {' / '.join(STAGES)}; "
        "peak MB: the process's peak resident memory so far)"
    )
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    return 0
