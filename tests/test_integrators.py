"""The time schemes of the explicit accelerations: formulas, order, and their memory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from isph.errors import UnknownNameError
from isph.flow.integrators import SCHEMES, AdamsBashforth, ForwardEuler
from isph.flow.projection.state import StepState


def test_ab2_extrapolates_the_fluid_rows_with_the_variable_step_formula():
    ab = AdamsBashforth()
    fluid = np.array([True, True, False])
    a0 = np.array([[1.0, 2.0], [0.0, -1.0], [5.0, 5.0]])
    np.testing.assert_array_equal(ab.extrapolate(a0, fluid, 0.1), a0)  # first step: Euler
    a1 = a0 + 1.0
    out = ab.extrapolate(a1, fluid, 0.05)
    np.testing.assert_allclose(out[:2], a1[:2] + 0.05 / (2 * 0.1) * 1.0)
    np.testing.assert_array_equal(out[2], a1[2])  # not a fluid row
    np.testing.assert_array_equal(ab.extrapolate(np.ones((4, 2)), np.ones(4, bool), 0.05),
                                  np.ones((4, 2)))  # the set changed size: Euler  # fmt: skip


@pytest.mark.parametrize(("name", "order"), [("euler", 1), ("ab2", 2)])
def test_each_scheme_integrates_du_dt_with_its_order(name, order):
    """u' = a(t) = cos t on [0, 1] by u += dt a*: the error falls as dt^order."""

    def error(steps: int) -> float:
        scheme, u, dt = SCHEMES.get(name)(), 0.0, 1.0 / steps
        for k in range(steps):
            a = np.array([[np.cos(k * dt)]])
            u += dt * scheme.extrapolate(a, np.array([True]), dt)[0, 0]
        return abs(u - np.sin(1.0))

    rate = np.log2(error(200) / error(400))
    assert rate == pytest.approx(order, abs=0.1)


def test_a_restricted_scheme_hands_its_history_back():
    ab = AdamsBashforth(np.arange(10.0).reshape(5, 2), 0.1)
    idx = np.array([1, 3])
    part = ab.restricted(idx)
    np.testing.assert_array_equal(part.acceleration, ab.acceleration[idx])
    part.extrapolate(np.full((2, 2), 7.0), np.ones(2, bool), 0.2)
    ab.absorb(part, idx, 5)
    assert ab.dt == 0.2
    np.testing.assert_array_equal(ab.acceleration[idx], 7.0)
    assert not np.delete(ab.acceleration, idx, axis=0).any()  # nothing for the others
    assert ForwardEuler().restricted(idx).state_dict() == ({}, {})


def test_the_step_state_saves_the_scheme_and_loads_checkpoints_written_before_it():
    state = StepState()
    state.time_scheme("ab2").extrapolate(np.ones((3, 2)), np.ones(3, bool), 0.1)
    state.time_scheme("ab2").extrapolate(2 * np.ones((3, 2)), np.ones(3, bool), 0.2)
    arrays, meta = state.state_dict()
    assert meta["scheme"] == "ab2" and meta["acceleration_dt"] == 0.2
    back = StepState()
    back.load_state_dict(arrays, meta)
    np.testing.assert_array_equal(back.scheme.acceleration, 2.0)
    old_meta = {k: v for k, v in meta.items() if k != "scheme"}  # an older checkpoint's
    older = StepState()
    older.load_state_dict(arrays, old_meta)
    assert isinstance(older.scheme, AdamsBashforth) and older.scheme.dt == 0.2
    none = StepState()
    none.load_state_dict({}, {})
    assert none.scheme is None
    permuted = state.permuted(np.array([2, 0, 1]))
    assert permuted.scheme is not state.scheme and permuted.scheme.dt == 0.2
    assert state.time_scheme("euler").NAME == "euler"  # the scene names another: fresh


def test_an_unknown_scheme_is_refused_with_the_valid_names():
    from isph.apps.scenes import cavity

    scene = cavity.make_scene(10, 100.0, 0.1)
    bad = dataclasses.replace(scene, time=dataclasses.replace(scene.time, scheme="rk4"))
    with pytest.raises(UnknownNameError, match=r"scene\.time\.scheme 'rk4'.*euler, ab2"):
        bad.check()
