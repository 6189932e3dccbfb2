"""Wave gauges against the surfaces of lattices whose surface is known."""

from __future__ import annotations

import numpy as np
import pytest

from isph.errors import InputError
from isph.flow.gauges import surface_elevation
from isph.geometry import lattice


@pytest.mark.parametrize("dim", [2, 3])
def test_a_flat_lattice_reads_its_surface_half_a_spacing_above_the_top_particles(dim):
    """Cell-centred lattice of depth 1: the top particles at 1 - dx/2, the fluid's
    surface at 1, where C falls through half the lattice value."""
    dx = 0.05
    x = lattice((0.0,) * dim, (1.0,) * dim, dx)
    gauges = np.full((5, dim - 1), 0.5)
    gauges[:, 0] = np.linspace(0.3, 0.7, 5)
    eta = surface_elevation(x, dx**dim, gauges, 1.3 * dx, dx)
    np.testing.assert_allclose(eta, 1.0, atol=0.01 * dx)


def test_the_reading_follows_a_tilted_surface_and_is_nan_off_the_fluid():
    dx = 0.02
    x = lattice((0.0, 0.0), (2.0, 1.0), dx)
    slope = 0.05
    x[:, 1] *= 1.0 + slope * (x[:, 0] - 1.0)  # columns stretched: surface 1 + 0.05 (x - 1)
    g = np.array([0.5, 1.0, 1.5, 5.0])
    volume = dx * dx * (1.0 + slope * (x[:, 0] - 1.0))
    eta = surface_elevation(x, volume, g, 1.3 * dx, dx)
    np.testing.assert_allclose(eta[:3], 1.0 + slope * (g[:3] - 1.0), atol=0.02 * dx)
    assert np.isnan(eta[3])


def test_a_surface_particle_drifting_across_a_column_moves_the_reading_continuously():
    """The highest particle of a dx-wide column drops by a spacing when the top particle
    drifts into the next column; the gauge there moves by a small fraction of it."""
    dx = 0.05
    x = lattice((0.0, 0.0), (1.0, 1.0), dx)
    top = np.flatnonzero(np.isclose(x[:, 1], 1.0 - dx / 2) & np.isclose(x[:, 0], 0.525))[0]
    before = surface_elevation(x, dx * dx, [0.525], 1.3 * dx, dx)[0]
    x[top, 0] += 0.6 * dx  # into the next column (0.55 .. 0.60)
    after = surface_elevation(x, dx * dx, [0.525], 1.3 * dx, dx)[0]
    column = x[(x[:, 0] >= 0.5) & (x[:, 0] < 0.55), 1].max()
    assert 1.0 - dx / 2 - column == pytest.approx(dx)  # the column's top fell a spacing
    assert abs(after - before) < 0.15 * dx  # 0.10 dx


def test_bad_gauge_arguments_are_refused_by_name():
    x = lattice((0.0, 0.0), (1.0, 1.0), 0.1)
    with pytest.raises(InputError, match="gauges"):
        surface_elevation(x, 0.01, [np.nan], 0.13, 0.1)
    with pytest.raises(InputError, match="level"):
        surface_elevation(x, 0.01, [0.5], 0.13, 0.1, level=1.5)
    with pytest.raises(InputError, match="x must"):
        surface_elevation(x[:, :1], 0.01, [0.5], 0.13, 0.1)


def test_a_droplet_above_the_surface_does_not_move_the_reading():
    """A lone particle 5 dx above the surface (spray) carries no half concentration:
    the gauge still reads the bulk's surface (the line sampled over the whole depth)."""
    dx = 0.05
    x = lattice((0.0, 0.0), (1.0, 1.0), dx)
    drop = np.vstack([x, [[0.5, 1.25]]])
    eta = surface_elevation(drop, dx * dx, [0.5], 1.3 * dx, dx)
    np.testing.assert_allclose(eta, 1.0, atol=0.01 * dx)
