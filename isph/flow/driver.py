"""Drive a simulation to its end time: output schedule, progress, breakdowns
(its summary: :mod:`isph.flow.summary`).

:class:`Driver` steps a :class:`~isph.flow.simulation.Simulation` one step at a
time, landing exactly on the frame and checkpoint times of its
:class:`~isph.flow.run_output.RunOutput`.  Before every step it keeps the state in
memory (:meth:`Simulation.state` without records: a copy of the particle
arrays and warm starts), so a step that fails loses nothing:

* a Poisson solve that did not converge, after the step's own fallback chain
  (``scene.solver.fallback_chain``, tried inside the step, the links used in
  ``StepRecord.fallbacks``), is taken again from the kept state with the
  fallback solver settings (:data:`FALLBACK`: GMRES + ILU) for that step only,
  the last resort; if that fails too the run stops;
* a :class:`~isph.errors.SolverBreakdownError` (non-finite state, a particle
  jumping more than h) or a non-finite record stops the run.

A stopped run goes back to the kept state, writes its frame and a checkpoint
(the run can be resumed from it, e.g. with a smaller CFL number), and raises
:class:`SolverBreakdownError` naming the step, the time and the cause.  Any
other exception (an observer's, Ctrl-C) also leaves a checkpoint of the last
good state before it propagates.

Observers of the simulation are called once per accepted step, never for an
attempt that was rolled back.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from ..errors import InputError, SolverBreakdownError
from ..poisson import BACKENDS
from .projection import StepRecord
from .run_output import RunOutput
from .simulation import Simulation, landing_times, reached

__all__ = ["FALLBACK", "Driver"]

#: solver settings for the second attempt of a step whose Poisson solve did not converge
FALLBACK = {"method": "gmres", "preconditioner": "ilu", "maxiter": None}


class Driver:
    """Run `sim` with `output`, a progress bar and breakdown handling.

    Parameters
    ----------
    sim : Simulation
    output : RunOutput, optional
        Frames and checkpoints (none without it).
    progress : bool
        Show a tqdm bar over simulated time (stderr).
    fallback : dict or None
        :class:`~isph.flow.scene.SolverSettings` fields for the retry of an
        unconverged step; None: no retry.

    Attributes
    ----------
    status : str
        "ready", "running", "completed", "breakdown" or "interrupted".
    message : str
        Why the run stopped (empty if it completed).
    retried_steps : list of int
        Steps that needed the fallback solver.
    elapsed : float
        Wall-clock seconds spent in :meth:`run` (output and progress included).
    """

    def __init__(
        self,
        sim: Simulation,
        output: RunOutput | None = None,
        *,
        progress: bool = True,
        fallback: Mapping[str, Any] | None = FALLBACK,
    ) -> None:
        if fallback is not None:
            valid = {f.name for f in dataclasses.fields(sim.scene.solver)}
            unknown = set(fallback) - valid
            if unknown:
                raise InputError(f"fallback: unknown solver settings {sorted(unknown)}")
            solver = dataclasses.replace(sim.scene.solver, **fallback)
            BACKENDS.get(solver.backend).check(solver.method, solver.preconditioner)
        self.sim, self.output, self.progress = sim, output, progress
        self.fallback = dict(fallback) if fallback is not None else None
        self.status, self.message = "ready", ""
        self.retried_steps: list[int] = []
        self.elapsed = 0.0
        self.t_start = sim.t
        self.t_end = sim.t

    # --- the loop -----------------------------------------------------------------------

    def run(self, t_end: float | None = None, stops: Iterable[float] = ()) -> Simulation:
        """Step to `t_end` (default the scene's), landing on every output time and on
        every time in `stops` (sampling times of a case's observers)."""
        sim = self.sim
        t_end = sim.scene.time.t_end if t_end is None else float(t_end)
        if not t_end >= sim.t:
            raise InputError(f"t_end = {t_end!r} lies before the simulation time {sim.t!r}")
        self.t_start, self.t_end, self.status, self.message = sim.t, t_end, "running", ""
        start, steps0 = time.perf_counter(), sim.steps
        bar = tqdm(
            total=t_end, initial=sim.t, disable=not self.progress, unit="s", mininterval=0.5,
            desc=sim.scene.name, dynamic_ncols=True,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/{total:.4g} "
            "[{elapsed}<{remaining}{postfix}]",
        )  # fmt: skip
        try:
            if self.output is not None:
                self.output.attach(sim)
            due = [*stops, *(self.output.stops(sim.t, t_end) if self.output else [])]
            for mark in landing_times(sim.t, t_end, due):
                while not reached(sim.t, mark):
                    rec = self._step(mark)
                    rate = (sim.steps - steps0) / max(time.perf_counter() - start, 1e-9)
                    bar.set_postfix_str(
                        f"{rate:.3g} steps/s, it {rec.iterations}, res {rec.residual:.1e}",
                        refresh=False,
                    )
                    bar.update(sim.t - bar.n)
            if self.output is not None:
                self.output.finish(sim)
        except KeyboardInterrupt:
            self.status = "interrupted"
            self.message = self.message or f"interrupted at step {sim.steps}, t = {sim.t:.6g}"
            raise
        except BaseException as exc:
            if self.status == "running":  # not a breakdown (which says all in its message)
                where = f"; {self.message}" if self.message else ""
                self.status, self.message = "failed", f"{type(exc).__name__}: {exc}{where}"
            raise
        finally:
            bar.close()
            self.elapsed += time.perf_counter() - start
        self.status = "completed"
        return sim

    def _step(self, until: float) -> StepRecord:
        """One accepted step (with the fallback retry); rolls back and stops on failure."""
        sim = self.sim
        good = sim.state(records=False)
        try:
            rec = self._attempt(until, None)
            if not rec.converged:
                self._rollback(good)
                rec = self._retry(until, rec)
            for observer in sim.observers:
                observer(sim, rec)
            return rec
        except SolverBreakdownError as exc:
            self._rollback(good)
            raise self._stopped(exc) from exc
        except BaseException:
            self._rollback(good)
            saved = self._save_last_good(frame=False)
            if saved:
                self.message = (
                    f"stopped at step {sim.steps + 1}; the last good state "
                    f"(step {sim.steps}, t = {sim.t:.6g}) is checkpointed in {saved}"
                )
            raise

    def _retry(self, until: float, first: StepRecord) -> StepRecord:
        """The step again with the fallback solver settings, or the error that stops the run."""
        solver = self.sim.scene.solver
        if self.fallback is None or self._same_as_primary():
            raise SolverBreakdownError(_unconverged(first, solver))
        try:
            rec = self._attempt(until, self.fallback)
        except SolverBreakdownError:
            raise
        except Exception as exc:  # e.g. an ILU factorisation that fails
            raise SolverBreakdownError(
                f"{_unconverged(first, solver)}, and the fallback "
                f"({_settings(self.fallback)}) failed: {exc}"
            ) from exc
        if not rec.converged:
            fallback = dataclasses.replace(solver, **self.fallback)
            raise SolverBreakdownError(
                f"{_unconverged(first, solver)}, nor with the fallback: "
                f"{_unconverged(rec, fallback)}"
            )
        self.retried_steps.append(self.sim.steps)
        return rec

    def _attempt(self, until: float, settings: Mapping[str, Any] | None) -> StepRecord:
        """sim.step with the observers held back (and other solver settings, if given)."""
        sim = self.sim
        observers, sim.observers = sim.observers, []
        solver = sim.scene.solver
        if settings:
            sim.scene.solver = dataclasses.replace(solver, **settings)
        try:
            rec = sim.step(until)
        finally:
            sim.observers = observers
            sim.scene.solver = solver
        bad = sim.particles.check_finite()
        if bad is None and not all(map(math.isfinite, (rec.residual, rec.kinetic_energy))):
            bad = "residual or kinetic energy"
        if bad is not None:
            raise SolverBreakdownError(f"non-finite {bad} after the step to t = {sim.t:.6g}")
        return rec

    def _same_as_primary(self) -> bool:
        s = self.sim.scene.solver
        return all(getattr(s, k) == v for k, v in self.fallback.items())

    def _rollback(self, good: tuple[dict, dict]) -> None:
        wall = self.sim.wall_time  # the failed attempt did cost time
        self.sim.restore(*good)
        self.sim.wall_time = wall

    def _save_last_good(self, *, frame: bool) -> Path | None:
        """Frame and checkpoint of the (restored) last good state; never raises."""
        if self.output is None:
            return None
        try:
            if frame:
                self.output.write_frame(self.sim)
            return self.output.write_checkpoint(self.sim)
        except Exception as exc:  # the original failure matters more
            warnings.warn(f"could not save the last good state: {exc}", stacklevel=3)
            return None

    def _stopped(self, exc: SolverBreakdownError) -> SolverBreakdownError:
        """Save the last good state; the error that stops the run, with what to do next."""
        sim = self.sim
        msg = f"run stopped at step {sim.steps + 1} (from t = {sim.t:.6g}): {exc}"
        saved = self._save_last_good(frame=True)
        if saved is not None:
            msg += (
                f". The last good state (step {sim.steps}, t = {sim.t:.6g}) is in {saved}"
                f"{' and its frame in ' + str(self.output.pvd_path) if self.output.frames else ''}"
                f"; resume from {self.output.directory} (e.g. with a smaller scene.time.cfl "
                "or another solver)"
            )
        self.status, self.message = "breakdown", msg
        return SolverBreakdownError(msg)


def _settings(s: Any) -> str:
    get = s.get if isinstance(s, Mapping) else lambda k, d=None: getattr(s, k, d)
    return f"{get('method')} + {get('preconditioner')}, maxiter {get('maxiter')}"


def _unconverged(rec: StepRecord, solver: Any) -> str:
    return (
        f"the Poisson solve did not converge ({_settings(solver)}: relative residual "
        f"{rec.residual:.3g} > rtol {rec.rtol:.3g} after {rec.iterations} iterations)"
    )
