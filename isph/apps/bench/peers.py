"""``isph bench peers``: isph's Taylor-Green step side by side with PySPH's ISPH.

The same problem in both codes: the doubly periodic Taylor-Green vortex at
``--nx`` particles across and Reynolds number ``--re``; PySPH's example
``pysph.examples.taylor_green --scheme isph --shift-freq 1`` (its ISPH with
shifting every step, serial, no output) and isph's ``isph.apps.scenes.taylor_green``
on its defaults.  Each code runs ``--repeat`` times, alternating, on the same
machine, after one untimed warm-up run of each (PySPH compiles its kernels on
the first run, isph's numba on its first steps); the time per step is the
median over the repetitions, PySPH's from its own "Run took" line over its
``--steps`` steps (its set-up excluded), isph's the median of ``--steps`` timed
steps after ten untimed ones.  Both codes choose their own dt, so the time per
simulated second is reported too.

PySPH is not a dependency.  To install it (about 5 minutes, into any virtual
environment; ``--pysph-python`` names its interpreter)::

    pip install cython mako compyle numpy cyarray pytools beaker setuptools wheel h5py scipy
    pip install --no-build-isolation pysph==1.0b2
    pip install mpi4py            # only after PySPH

Its shifting schemes need ``mpi4py.MPI`` imported first when run serially,
which the benchmark does.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from ...config import one_blas_thread
from ..scenes import taylor_green
from .step import bench_scene

__all__ = ["INSTALL", "PeerTiming", "add_arguments", "pysph_step", "run", "run_took"]

INSTALL = (
    "PySPH is not installed for {python}.  Install it (about 5 minutes):\n"
    "  pip install cython mako compyle numpy cyarray pytools beaker setuptools wheel h5py scipy\n"
    "  pip install --no-build-isolation pysph==1.0b2\n"
    "  pip install mpi4py   # only after PySPH\n"
    "then run `isph bench peers --pysph-python PATH/TO/ITS/python`."
)

#: runs PySPH's example as its command line would, mpi4py.MPI imported first
_PYSPH = (
    "import mpi4py.MPI, runpy, sys; sys.argv = ['taylor_green'] + sys.argv[1:]; "
    "runpy.run_module('pysph.examples.taylor_green', run_name='__main__')"
)


@dataclass
class PeerTiming:
    """One code's time per step and its dt."""

    ms_per_step: float
    dt: float

    @property
    def ms_per_unit_time(self) -> float:
        return self.ms_per_step / self.dt


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--nx", type=int, default=50, help="particles across (default 50)")
    p.add_argument("--re", type=float, default=100.0, help="Reynolds number (default 100)")
    p.add_argument("--steps", type=int, default=100, help="timed steps per run (default 100)")
    p.add_argument("--repeat", type=int, default=3, help="alternating runs of each code")
    p.add_argument("--pysph-python", default=sys.executable,
                   help="the Python interpreter that has PySPH (default: this one)")  # fmt: skip
    p.add_argument("--out", default=None, help="also write the table to this file")


def has_pysph(python: str) -> bool:
    """Whether `python` can import pysph and mpi4py."""
    probe = subprocess.run([python, "-c", "import pysph, mpi4py"], capture_output=True)
    return probe.returncode == 0


def run_took(log: str) -> tuple[float, float]:
    """(seconds of the run, dt) from the output of PySPH's example (its "Run took: X
    secs" and "dt = Y" lines); ValueError if either is missing."""
    took = re.search(r"Run took:\s*([0-9.eE+-]+)\s*secs", log)
    dt = re.search(r"dt\s*=\s*([0-9.eE+-]+)", log)
    if took is None or dt is None:
        raise ValueError(f"no 'Run took' / 'dt =' line in PySPH's output:\n{log[-2000:]}")
    return float(took.group(1)), float(dt.group(1))


def pysph_step(python: str, nx: int, re_: float, steps: int) -> PeerTiming:
    """One serial run of PySPH's ISPH Taylor-Green for `steps` steps, no output."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [python, "-c", _PYSPH, "--scheme", "isph", "--shift-freq", "1", "--nx", str(nx),
               "--re", str(re_), "--max-steps", str(steps), "--disable-output", "--no-openmp",
               "-d", out]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=out)
    if proc.returncode != 0:
        raise RuntimeError(f"PySPH failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    seconds, dt = run_took(proc.stdout + proc.stderr)
    return PeerTiming(1e3 * seconds / steps, dt)


def isph_step(nx: int, re_: float, steps: int, warmup: int = 10) -> PeerTiming:
    """The median time of `steps` steps of isph's Taylor-Green after `warmup` steps
    (:func:`isph.apps.bench.step.bench_scene`)."""
    with one_blas_thread():
        r = bench_scene(taylor_green.make_scene(nx, re_, 1e9), steps, warmup)
    return PeerTiming(r["ms_per_step"], r["dt"])


def run(args: argparse.Namespace) -> int:
    if not has_pysph(args.pysph_python):
        print(INSTALL.format(python=args.pysph_python), file=sys.stderr)
        return 2
    lines: list[str] = []

    def say(line: str) -> None:
        print(line, flush=True)
        lines.append(line)

    say(f"# Taylor-Green, nx {args.nx}, Re {args.re:g}: PySPH 1.0b2 ISPH (--shift-freq 1, "
        f"serial) against isph's defaults; {args.repeat} alternating runs, medians")  # fmt: skip
    pysph_step(args.pysph_python, args.nx, args.re, 5)  # warm-up: PySPH compiles
    isph_step(args.nx, args.re, 5, warmup=5)  # warm-up: numba's cache
    runs: dict[str, list[PeerTiming]] = {"PySPH": [], "isph": []}
    for _ in range(args.repeat):
        runs["PySPH"].append(pysph_step(args.pysph_python, args.nx, args.re, args.steps))
        runs["isph"].append(isph_step(args.nx, args.re, args.steps))
    say(f"{'code':8s} {'ms/step':>9s} {'dt':>9s} {'ms per unit time':>17s}   runs (ms/step)")
    med = {}
    for code, rows in runs.items():
        ms = float(np.median([r.ms_per_step for r in rows]))
        dt = float(np.median([r.dt for r in rows]))
        med[code] = PeerTiming(ms, dt)
        each = ", ".join(f"{r.ms_per_step:.1f}" for r in rows)
        say(f"{code:8s} {ms:9.1f} {dt:9.2e} {ms / dt:17.0f}   {each}")
    say(
        f"PySPH / isph: x{med['PySPH'].ms_per_step / med['isph'].ms_per_step:.2f} per step, "
        f"x{med['PySPH'].ms_per_unit_time / med['isph'].ms_per_unit_time:.2f} per unit time"
    )
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("\n".join(lines) + "\n")
    return 0
