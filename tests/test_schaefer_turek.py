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


def test_the_shedding_frequency_and_maxima_of_a_noisy_sine():
    """A sine of 2.7 Hz sampled at uneven times under white noise of 0.3 of its amplitude
    (the force noise of an open channel): the spectral peak within the resolution of
    4 s (0.25 Hz: the bin is 0.25 / 2 here), the smoothed maximum within 10 % of 1
    (measured 1.073: the noise left after averaging ~46 samples, less the average's
    2.6 % attenuation of the sine)."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 4.0, 4000))
    clean = np.sin(2 * np.pi * 2.7 * t + 0.4)
    noisy = 0.3 + clean + 0.3 * rng.standard_normal(t.size)
    f = st.strouhal(t, noisy)
    assert f == pytest.approx(2.7, abs=0.125)
    assert noisy.max() > 1.8  # the raw maximum is the noise's
    peak = st.smoothed(t, noisy, 1.0 / (st.SMOOTHING * f)).max() - 0.3
    assert peak == pytest.approx(1.0, rel=0.1)
    np.testing.assert_array_equal(st.smoothed(t, noisy, 0.0), noisy)
    assert np.isnan(st.strouhal(t[:10], np.ones(10)))


def test_the_scene_is_the_benchmark_and_refuses_another():
    scene = st.make_scene(10)
    assert scene.dx == pytest.approx(st.D / 10) and scene.solids[0].name == "cylinder"
    x = np.array([[0.0, st.H / 2], [0.0, 0.0]])
    inflow = scene.effects["open_boundaries"]["inflow"]["velocity"](x, 0.0)
    np.testing.assert_allclose(inflow[:, 0], [0.3, 0.0])  # U_max on the axis, 0 at the wall
    with pytest.raises(InputError, match="benchmark '3D-1'"):
        st.make_scene(10, "3D-1")
