"""The stress suite: hard cases of the solver, each a row with a criterion, the
measured value, pass or fail and the wall time (``isph stress [--quick]``).

Cases register in :data:`CASES` (:func:`hard_case`); the Poisson rows live in
:mod:`.poisson_cases`, :mod:`.breakdown_cases` and :mod:`.scale_cases`, the
simulator's in :mod:`.flow_cases`.
"""

from . import breakdown_cases, flow_cases, poisson_cases, scale_cases  # noqa: F401 - they register
from .base import CASES, Measurement, StressCase, StressRow, hard_case, run_case
from .report import format_markdown, format_text, write_report
from .runner import run_stress

__all__ = [
    "CASES",
    "Measurement",
    "StressCase",
    "StressRow",
    "format_markdown",
    "format_text",
    "hard_case",
    "run_case",
    "run_stress",
    "write_report",
]
