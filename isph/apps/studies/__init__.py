"""Accuracy-versus-time studies behind ``isph study`` (see :mod:`isph.apps.studies.command`).

Modules, in data-flow order: ``records`` (rows, CSV, Pareto fronts, orders,
Markdown), ``poisson`` and ``flows`` (the runs), ``plots``, ``poisson_findings``
(what the Poisson rows say), ``poisson_report`` and ``flow_report``.  The
rtol = "auto" rule they measure is the solver's own, :mod:`isph.poisson.tolerance`.
"""
