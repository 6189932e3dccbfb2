"""Physics terms: one small module per effect, built only when a scene names it.

Each term is a :class:`~isph.flow.physics.base.Term` subclass registered in
:data:`PHYSICS` under the name scenes use.  A term provides the hooks
(methods of ``Term``) it overrides; :class:`Physics` builds the named terms of a scene and
keeps one list per hook, so the time step calls exactly the terms that exist
("if (m_viscosity) m_viscosity->step();" in SPlisHSPlasH's words) and an
effect a scene does not name is never constructed.
"""

from . import (  # noqa: F401  (registration)
    density_relaxation,
    eulerian,
    free_surface,
    gravity,
    moving_solids,
    moving_walls,
    open_boundaries,
    periodic,
    shifting,
    viscosity,
)
from .base import PHYSICS, Param, Physics, Term

__all__ = ["PHYSICS", "Param", "Physics", "Term"]
