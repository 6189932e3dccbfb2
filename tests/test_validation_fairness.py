"""The cavity's validation is fair: its interpolation, on the same kind of particle
distribution with the walls included, reproduces a prescribed smooth field.

The field vanishes on the side walls and the bottom and follows a smooth lid profile;
the wall particles carry its value on the face, as a moving wall's particles carry
the wall velocity.  Read through the wall particles' ghost velocities (what
``isph.apps.scenes.cavity`` interpolates) it is recovered at Ghia's 17 points to
1e-4 at nx 25 and to second order beyond; read with the wall velocity itself behind
the face it would be biased by 1e-2 near the walls, more than the cavity's error.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_projection import shaken

from isph.apps.scenes import cavity
from isph.flow.projection import ghost_field
from isph.flow.simulation import Simulation
from isph.operators import interpolate


def field(x: np.ndarray) -> np.ndarray:
    X, Y = x[:, 0], x[:, 1]
    return np.c_[Y**2 * 16 * X**2 * (1 - X) ** 2, np.sin(np.pi * X) * np.sin(np.pi * Y)]


def errors(nx: int, through_ghosts: bool = True) -> float:
    sim = shaken(Simulation(cavity.make_scene(nx, 100.0, 1.0)), 0.25)
    ps = sim.particles
    f = ps.fluid
    ps.v[f] = field(ps.x[f])
    ps.v[~f] = field(np.clip(ps.x[~f], 0.0, 1.0))  # the value on the wall face
    values = ghost_field(ps, sim.scene, sim.physics) if through_ghosts else ps.v
    ref = cavity.ghia(100.0)
    on_u = np.c_[np.full(17, 0.5), ref[:, 0]]
    on_v = np.c_[ref[:, 2], np.full(17, 0.5)]
    u = interpolate(ps.x, on_u, values[:, 0], sim.scene.h)
    v = interpolate(ps.x, on_v, values[:, 1], sim.scene.h)
    return float(max(np.abs(u - field(on_u)[:, 0]).max(), np.abs(v - field(on_v)[:, 1]).max()))


def test_ghost_interpolation_recovers_a_prescribed_field_to_second_order():
    coarse, fine = errors(25), errors(50)
    assert coarse < 5e-4  # measured 2.5e-4
    assert fine < coarse / 4  # measured 3.1e-5: order 3


@pytest.mark.parametrize("nx", [25])
def test_the_wall_velocity_behind_the_face_would_bias_the_score(nx):
    assert errors(nx, through_ghosts=False) > 20 * errors(nx)  # measured 2.6e-2
