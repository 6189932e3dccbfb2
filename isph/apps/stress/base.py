"""The registry of hard cases and the typed row each one returns.

A hard case is a small function ``run(quick) -> Measurement`` registered with
:func:`hard_case` under a name, a group (``poisson``, ``breakdown``, ``scale``;
the simulator's rows are meant to join as more groups) and the criterion it
checks, in words.  :func:`run_case` times it and turns it into a
:class:`StressRow`; an exception that the case did not expect is a failed row
saying so, never a crash of the suite.
"""

from __future__ import annotations

import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ...registry import Registry

__all__ = ["CASES", "Measurement", "StressCase", "StressRow", "hard_case", "run_case"]


@dataclass(frozen=True)
class Measurement:
    """What a case measured (in words and numbers) and whether it met its criterion."""

    measured: str
    passed: bool


@dataclass(frozen=True)
class StressCase:
    """A registered hard case.

    Attributes
    ----------
    name, group, criterion : str
    run : callable
        ``run(quick: bool) -> Measurement``; `quick` selects the small sizes.
    modes : tuple of str
        ``("quick", "full")`` or ``("full",)`` for cases too long for CI.
    resumable : bool
        The full size runs for hours: it is called ``run(quick, directory=...)``
        and checkpoints there, continuing from the folder's last checkpoint when
        run again (:func:`run_case`).
    """

    name: str
    group: str
    criterion: str
    run: Callable[..., Measurement]
    modes: tuple[str, ...] = ("quick", "full")
    resumable: bool = False

    @property
    def slug(self) -> str:
        """The name as a folder name ("cavity, Re 3200" -> "cavity_re_3200")."""
        return "_".join("".join(c if c.isalnum() else " " for c in self.name.lower()).split())


@dataclass(frozen=True)
class StressRow:
    """One row of the stress table."""

    case: str
    group: str
    mode: str
    criterion: str
    measured: str
    passed: bool
    seconds: float

    @property
    def status(self) -> str:
        return "pass" if self.passed else "FAIL"


CASES: Registry[StressCase] = Registry("stress case", argument="case")


def hard_case(
    name: str, group: str, criterion: str, *, full_only: bool = False, resumable: bool = False
) -> Callable[[Callable[..., Measurement]], Callable[..., Measurement]]:
    """Decorator: register ``run(quick) -> Measurement`` as the hard case `name`
    (``run(quick, directory=None)`` if `resumable`)."""

    def add(run: Callable[..., Measurement]) -> Callable[..., Measurement]:
        modes = ("full",) if full_only else ("quick", "full")
        CASES.add(name, StressCase(name, group, criterion, run, modes, resumable))
        return run

    return add


def run_case(case: StressCase, quick: bool, workdir: Path | None = None) -> StressRow:
    """Run one case in the given mode and time it (warnings silenced: rows report).

    A resumable case's full size checkpoints in ``workdir/runs/<slug>`` (if
    `workdir` is given) and continues from there when run again; delete that
    folder to run it afresh.
    """
    mode = "quick" if quick else "full"
    kwargs = {}
    if case.resumable and not quick and workdir is not None:
        kwargs["directory"] = Path(workdir) / "runs" / case.slug
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = case.run(quick, **kwargs)
    except Exception as exc:  # the suite reports every case, whatever one of them does
        last = traceback.extract_tb(exc.__traceback__)[-1]
        m = Measurement(
            f"unexpected {type(exc).__name__}: {exc} ({last.filename}:{last.lineno})", False
        )
    return StressRow(
        case.name, case.group, mode, case.criterion, m.measured, m.passed,
        time.perf_counter() - t0,
    )  # fmt: skip
