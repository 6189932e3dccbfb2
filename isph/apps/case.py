"""The frame of a case script: common command-line options and one call that runs it.

A case script builds its scene and hands it over::

    from isph.apps.case import case_arguments, run_case

    args = case_arguments("Lid-driven cavity at Re = 100", {"nx": 32, "t_end": 10.0}).parse_args()
    scene = build_scene(args.nx)
    run_case(scene, args, validate=compare_with_ghia, figures=draw)

:func:`run_case` applies the options to the scene, runs it with frames,
checkpoints, a progress bar and breakdown handling (:class:`isph.flow.driver.Driver`),
resumes it with ``--resume DIR``, calls ``validate(sim) -> {name: error}`` and
``figures(sim, out_dir)``, and writes ``summary.json`` into the output folder.
The scenes of the repository's scripts (``cases/``), with their validations and
figures, are in :mod:`isph.apps.scenes`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from ..errors import InputError, SolverBreakdownError
from ..flow.driver import Driver
from ..flow.invariants import InvariantCheck
from ..flow.projection import PAIR_WEIGHTS
from ..flow.run_output import RunOutput, resume
from ..flow.scene import Scene
from ..flow.simulation import Simulation
from ..flow.summary import format_summary, run_summary, write_summary
from ..poisson import BACKENDS
from ..poisson.tolerance import AUTO

__all__ = [
    "OPTIONS",
    "CaseOptions",
    "CaseParser",
    "apply_arguments",
    "case_arguments",
    "run_case",
]




@dataclasses.dataclass
class CaseOptions:
    """The common options of a case run (None: the scene's own setting), and the case's
    own options (``extra``, e.g. a Reynolds number).  The command line converts to it
    (:meth:`from_namespace`); a program may build one directly."""

    case: str = "case"
    nx: int | None = None
    t_end: float | None = None
    cfl: float | None = None
    out: str | None = None
    backend: str | None = None
    method: str | None = None
    preconditioner: str | None = None
    rtol: float | str | None = None
    weights: str | None = None
    output_every: float | None = None
    checkpoint_every: float | None = None
    resume: str | None = None
    quiet: bool = False
    check_invariants: bool = False
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_namespace(cls, args: argparse.Namespace | CaseOptions) -> CaseOptions:
        """The options of parsed arguments (the common ones by name, the rest extra)."""
        if isinstance(args, CaseOptions):
            return args
        given = vars(args)
        return cls(**{k: given[k] for k in OPTIONS if k in given},
                   extra={k: v for k, v in given.items() if k not in OPTIONS})  # fmt: skip

    def arguments(self) -> dict[str, Any]:
        """Every option as a JSON-able value (anything else by its str), the case's own
        beside the common ones."""
        simple = (str, int, float, bool, type(None))
        values = {**{k: getattr(self, k) for k in OPTIONS}, **self.extra}
        return {k: v if isinstance(v, simple) else str(v) for k, v in values.items()}


#: the common options (argparse dest names) whose defaults a case may set: CaseOptions's fields
OPTIONS = tuple(f.name for f in dataclasses.fields(CaseOptions) if f.name != "extra")


Validate = Callable[[Simulation], Mapping[str, Any]]
Figures = Callable[[Simulation, Path], Any]


def _number(kind: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        ok = value > 0 if kind == "positive" else value >= 0
        if not ok or value != value or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{text!r} must be a finite number {kind}")
        return value

    parse.__name__ = f"{kind} number"
    return parse


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


#: options whose None default means "the scene's setting"
_SCENE_OPTIONS = (
    "t_end", "cfl", "backend", "method", "preconditioner", "rtol", "weights", "output_every",
    "checkpoint_every",
)  # fmt: skip


class _Help(argparse.HelpFormatter):
    """Show a default when there is one, "the scene's" for scene settings left at None."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default not in (None, False, argparse.SUPPRESS):
            return f"{text} (default: %(default)s)"
        if action.dest in _SCENE_OPTIONS:
            return f"{text} (default: the scene's)"
        return text


class CaseParser(argparse.ArgumentParser):
    """The parser of a case: with ``--resume DIR`` the output folder ``out`` is DIR."""

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        ns, rest = super().parse_known_args(args, namespace)
        if getattr(ns, "resume", None):
            ns.out = ns.resume
        return ns, rest


def case_arguments(description: str, defaults: Mapping[str, Any] | None = None) -> CaseParser:
    """The parser of a case script with the common options (add your own to it).

    Parameters
    ----------
    description : str
        What the case is (``--help`` shows it).
    defaults : dict, optional
        Defaults of the common options by destination name (:data:`OPTIONS`):
        ``case`` (the name, default the script's file name), ``nx``, ``t_end``,
        ``output_every``, ... Options left at None mean "the scene's setting".
    """
    defaults = dict(defaults or {})
    unknown = set(defaults) - set(OPTIONS)
    if unknown:
        raise InputError(
            f"case_arguments: unknown defaults {sorted(unknown)}; valid: {', '.join(OPTIONS)}"
        )
    case = defaults.get("case") or Path(sys.argv[0]).stem or "case"
    p = CaseParser(description=description, formatter_class=_Help)
    add = p.add_argument
    add("--nx", type=_count, help="particles across the case's reference length")
    add("--t-end", type=_number("positive"), metavar="T", help="end time")
    add("--cfl", type=_number("positive"), help="CFL number: dt <= cfl h / max|u|")
    add("--out", metavar="DIR", help="output folder")
    add("--backend", choices=BACKENDS.names(), help="who solves the pressure equation")
    add("--method", choices=_names("methods"), help="Krylov solver of the pressure equation")
    add("--preconditioner", choices=_names("preconditioners"),
        help="its preconditioner (hypre: petsc backend only)")  # fmt: skip
    add("--rtol", type=_rtol, metavar="RTOL",
        help="relative residual the solve must reach, or 'auto' (matched to the "
        "discretisation error, isph.poisson.tolerance)")  # fmt: skip
    add("--weights", choices=PAIR_WEIGHTS.names(), help="pair weights of the projection")
    add("--output-every", type=_number(">= 0"), metavar="T",
        help="simulated time between frames, 0: no frames")  # fmt: skip
    add("--checkpoint-every", type=_number(">= 0"), metavar="T",
        help="simulated time between checkpoints, 0: only at the end")  # fmt: skip
    add("--resume", metavar="DIR",
        help="continue the run in DIR from its latest checkpoint (output goes to DIR)")  # fmt: skip
    add("--quiet", action="store_true", help="no progress bar, a one-line summary")
    add("--check-invariants", action="store_true",
        help="check mass, finiteness and walls after every step "
             "(isph.flow.invariants)")  # fmt: skip
    p.set_defaults(**{"case": case, "out": f"output/{case}", **defaults})
    return p


def _rtol(text: str) -> float | str:
    """--rtol: "auto" or a positive number."""
    return AUTO if text == AUTO else _number("positive")(text)


_rtol.__name__ = "rtol"  # argparse names the type in its error message


def _names(family: str) -> list[str]:
    """Every backend's `family` names ("methods" or "preconditioners"), in order: the
    scene checks them against its own backend."""
    names = (getattr(BACKENDS.get(b), family).names() for b in BACKENDS)
    return list(dict.fromkeys(n for group in names for n in group))


def apply_arguments(scene: Scene, args: CaseOptions | argparse.Namespace) -> Scene:
    """A copy of `scene` with the options of `args` applied (None: keep the scene's)."""
    opts = CaseOptions.from_namespace(args)

    def given(*names: str) -> dict[str, Any]:
        return {k: getattr(opts, k) for k in names if getattr(opts, k) is not None}

    output = {
        "directory": opts.resume or opts.out or f"output/{scene.name}",
        **{k: v for k, v in (("every", opts.output_every),
                             ("checkpoint_every", opts.checkpoint_every)) if v is not None},
    }  # fmt: skip
    return dataclasses.replace(
        scene,
        solver=dataclasses.replace(
            scene.solver, **given("backend", "method", "preconditioner", "rtol")
        ),
        projection=dataclasses.replace(scene.projection, **given("weights")),
        time=dataclasses.replace(scene.time, **given("t_end", "cfl")),
        output=dataclasses.replace(scene.output, **output),
    ).check()


def run_case(
    scene: Scene,
    args: CaseOptions | argparse.Namespace,
    validate: Validate | None = None,
    figures: Figures | None = None,
    *,
    observers: Iterable[Callable[[Simulation, Any], None]] = (),
    stops: Iterable[float] = (),
) -> dict[str, Any]:
    """Run a case with output, progress, checkpoints and resume; return its summary.

    `args` is a :class:`CaseOptions` (parsed arguments are converted to one).

    `observers` (``f(sim, record)``) are called after every accepted step; the
    run lands exactly on every time in `stops` (and on the frame and checkpoint
    times).  A resumed run's observers see only the steps after the checkpoint;
    an observer with ``state() -> dict`` (JSON-able) and ``restore(dict)`` has its
    state kept in every checkpoint and restored on resume (the cavity's averaging
    window: its samples before the checkpoint count).

    The summary (:func:`isph.flow.summary.run_summary`: particles, steps, wall_time_s,
    ms_per_step, active_effects, time split, solver statistics, status, output
    paths, ``validation`` = what `validate` returned, ``arguments``) is written to
    ``<out>/summary.json`` and printed.  If the run breaks down or is
    interrupted the summary is still written (status "breakdown" or
    "interrupted", with the message; after a breakdown with the validation and
    figures of the last good state) and the script exits with the message
    (:class:`SystemExit`, status 1; 130 for Ctrl-C) instead of a traceback;
    any other error writes the summary (status "failed") and propagates.  A setting
    the scene refuses (an :class:`~isph.errors.InputError` from the options) prints
    one line naming it and exits with status 2, as argparse's errors do.
    """
    opts = CaseOptions.from_namespace(args)
    try:
        scene = apply_arguments(scene, opts)
    except InputError as exc:  # a setting out of range: one line, as argparse's errors
        print(f"{scene.name}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    quiet = opts.quiet
    if opts.resume:
        try:
            sim, output = resume(
                opts.resume, scene, every=opts.output_every,
                checkpoint_every=opts.checkpoint_every,
            )  # fmt: skip
        except InputError as exc:
            raise SystemExit(f"{scene.name}: cannot resume: {exc}") from exc
    else:
        sim = Simulation(scene)
        settings = scene.output
        output = RunOutput(settings.directory, settings.every, settings.checkpoint_every)
    if opts.check_invariants:
        sim.observers.append(InvariantCheck(sim))
    output.add_observers(sim, observers)
    out_dir = output.directory
    driver = Driver(sim, output, progress=not quiet)
    extra = {"arguments": opts.arguments(), "command": list(sys.argv)}
    try:
        driver.run(scene.time.t_end, stops)
    except (SolverBreakdownError, KeyboardInterrupt) as exc:
        # after a breakdown the state is the last good one: validate it and draw
        # its figures too, so the run loses nothing it had computed
        salvaged = isinstance(exc, SolverBreakdownError)
        errors = _salvage(sim, out_dir, validate, figures) if salvaged else {}
        summary = run_summary(sim, driver, errors, **extra)
        write_summary(out_dir / "summary.json", summary)
        _report(summary, quiet)
        if isinstance(exc, KeyboardInterrupt):
            print(f"resume with: --resume {out_dir}", file=sys.stderr)
            raise SystemExit(130) from exc
        raise SystemExit(f"{scene.name}: {driver.message}") from exc
    except Exception:
        write_summary(out_dir / "summary.json", run_summary(sim, driver, **extra))
        raise  # an unexpected error: its traceback helps
    errors = dict(validate(sim)) if validate is not None else {}
    summary = run_summary(sim, driver, errors, **extra)
    write_summary(out_dir / "summary.json", summary)
    if figures is not None:
        figures(sim, out_dir)
    _report(summary, quiet)
    return summary


def _salvage(sim: Simulation, out_dir, validate, figures) -> dict[str, Any]:
    """Validation and figures of a stopped run's state; a failure of either is warned
    about, never allowed to hide why the run stopped."""
    errors: dict[str, Any] = {}
    try:
        errors = dict(validate(sim)) if validate is not None else {}
        if figures is not None:
            figures(sim, out_dir)
    except Exception as exc:  # reported: the breakdown is the news
        print(f"warning: the stopped run's validation or figures failed: {exc}", file=sys.stderr)
    return errors


def _report(summary: Mapping[str, Any], quiet: bool) -> None:
    if not quiet:
        print(format_summary(summary))
        return
    errors = ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                       for k, v in summary.get("validation", {}).items())  # fmt: skip
    print(
        f"{summary.get('case')}: {summary.get('status')} at t = {summary.get('t'):.6g}, "
        f"{summary.get('steps')} steps, {summary.get('wall_time_s', 0):.3g} s"
        + (f"; {errors}" if errors else "")
    )
