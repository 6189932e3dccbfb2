"""The scenes of the case scripts, inside the package: each builder with its observers,
its comparison with the reference data and its figures.

One small module per case (PySPH ships ``pysph.examples`` the same way, so that
every command works after ``pip install``): :mod:`.cavity` (lid-driven cavity
against Ghia et al.), :mod:`.taylor_green` (the decaying vortex against the
analytic solution), :mod:`.poiseuille` (start-up channel flow against the
series), :mod:`.hydrostatic` (a tank at rest, 2D and 3D), :mod:`.dam_break`
(the surge front against Koshizuka & Oka, 2D and 3D), :mod:`.standing_wave` and
:mod:`.elliptical_drop` (Monaghan's stretched drop against the exact ellipse);
:mod:`.tables` reads the published tables shipped in ``reference/``.  Each module's
``make_scene(...)`` returns a :class:`~isph.flow.scene.Scene`; the runnable scripts in
``cases/`` parse the options and hand the scene, the observers and the validation to
:func:`isph.apps.case.run_case`.  The studies and benchmarks build their scenes here.
"""

from . import cavity, dam_break, hydrostatic, poiseuille, tables, taylor_green

__all__ = ["cavity", "dam_break", "hydrostatic", "poiseuille", "tables", "taylor_green"]
