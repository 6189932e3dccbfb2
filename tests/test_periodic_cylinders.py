"""Stokes flow through a square array of cylinders against Sangani & Acrivos (1982)."""

from __future__ import annotations

import warnings

import pytest

from isph.apps.scenes import periodic_cylinders as pc
from isph.flow.simulation import Simulation


def test_the_drag_of_the_array_at_a_fifth_solid():
    """K = rho a L^2 / ((1 - Phi) mu U) at Phi = 0.2.  Measured: -2.6 % at nx 20
    (t = 0.5), +0.24 % at nx 40; Phi = 0.1 at nx 40: -0.38 %; the table holds 51.53."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the lattice points trimmed at r
        sim = Simulation(pc.make_scene(20, 0.2, 0.3))
    sim.run()
    res = pc.validate(sim, 0.2)
    assert res["K_reference"] == 51.53
    assert abs(res["K_error"]) < 0.05
    assert res["steady"] < 1e-3
    with pytest.raises(ValueError, match="not in the table"):
        pc.reference_drag(0.25)
