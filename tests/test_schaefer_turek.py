"""The Schaefer & Turek benchmark's pieces: the published ranges, the Strouhal number
of a known signal, and the refusal of an unknown benchmark (the runs themselves:
``cases/schaefer_turek.py``, docs/scenes.md)."""

from __future__ import annotations

import numpy as np
import pytest

from isph.apps.scenes import schaefer_turek as st
from isph.errors import InputError


def test_the_published_ranges_are_shipped_for_both_benchmarks():
    one, two = st.reference("2D-1"), st.reference("2D-2")
    assert one["cd"] == (5.57, 5.59) and one["dp"] == (0.1172, 0.1176)
    assert set(two) == {"cd_max", "cl_max", "st"} and two["st"] == (0.295, 0.305)
    assert st.mean_speed("2D-1") * st.D / st.NU == pytest.approx(20.0)
    assert st.mean_speed("2D-2") * st.D / st.NU == pytest.approx(100.0)


def test_the_strouhal_frequency_of_a_sampled_sine():
    t = np.sort(np.random.default_rng(0).uniform(0.0, 4.0, 4000))
    f = st.strouhal(t, 0.3 + np.sin(2 * np.pi * 2.7 * t + 0.4))
    assert f == pytest.approx(2.7, rel=2e-3)
    assert np.isnan(st.strouhal(t[:10], np.ones(10)))


def test_the_scene_is_the_benchmark_and_refuses_another():
    scene = st.make_scene(10)
    assert scene.dx == pytest.approx(st.D / 10) and scene.solids[0].name == "cylinder"
    x = np.array([[0.0, st.H / 2], [0.0, 0.0]])
    inflow = scene.effects["open_boundaries"]["inflow"]["velocity"](x, 0.0)
    np.testing.assert_allclose(inflow[:, 0], [0.3, 0.0])  # U_max on the axis, 0 at the wall
    with pytest.raises(InputError, match="benchmark '3D-1'"):
        st.make_scene(10, "3D-1")
