"""The applications on top of the library: what the ``isph`` command runs.

:mod:`.case` (the case scripts' options and :func:`~.case.run_case`),
:mod:`.scenes` (the cases' scenes, observers, reference comparisons and
figures), :mod:`.cli` (the ``isph`` command), :mod:`.verification` (``isph
verify``), :mod:`.studies` (``isph study``: accuracy against time),
:mod:`.stress` (``isph stress``: the hard cases), :mod:`.bench` (``isph bench``)
and :mod:`.figures` (``isph figures``).  Nothing below this layer imports from it.
"""
