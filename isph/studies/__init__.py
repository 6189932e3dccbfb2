"""Accuracy-versus-time studies behind ``isph study`` (see :mod:`isph.study`).

Modules, in data-flow order: ``tolerance`` (the rtol = "auto" rule),
``records`` (rows, CSV, Pareto fronts, orders, Markdown), ``poisson`` and
``flows`` (the runs), ``plots``, ``poisson_findings`` (what the Poisson rows say),
``poisson_report`` and ``flow_report``.
"""

from .tolerance import AutoTolerance, auto_rtol, discretisation_error, rtol_for_error

__all__ = ["AutoTolerance", "auto_rtol", "discretisation_error", "rtol_for_error"]
