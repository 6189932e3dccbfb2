"""Bad input, tried systematically (hypothesis): every corrupted argument of
``solve_poisson`` and ``solve`` gets an ``InputError`` subclass naming it.

Each example takes a valid problem, corrupts one argument in a drawn way (where,
with what value, with which shape) and checks the error's class and that its
message names the argument.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyamg.gallery import poisson

from isph.errors import InputError, UnknownNameError
from isph.kernels import KERNELS
from isph.poisson import LAPLACIANS, PRECONDITIONERS, SOLVERS, solve, solve_poisson
from isph.poisson.gallery import box_problem

PROBLEM = box_problem(2, 6, disorder="jittered", boundary="mixed")
N, D = PROBLEM.n, PROBLEM.dim
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
NAMES = {"method": SOLVERS, "preconditioner": PRECONDITIONERS, "laplacian": LAPLACIANS,
         "kernel": KERNELS}  # fmt: skip
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _field(kw: dict, name: str) -> np.ndarray:
    a = np.array(kw[name], dtype=float)
    return np.full(N, float(a)) if a.ndim == 0 else a.copy()


@st.composite
def corrupted_poisson(draw):
    """(keyword arguments, the argument named by the error, expected class)."""
    kw = PROBLEM.arguments()
    kind = draw(st.sampled_from([
        "non-finite", "shape", "non-positive", "empty", "dimension", "name", "setting",
        "mask", "density",
    ]))  # fmt: skip
    if kind == "non-finite":
        name = draw(st.sampled_from(["points", "f", "volume", "h", "x0"]))
        arr = np.zeros(N) if name == "x0" else (kw[name].copy() if name == "points"
                                                 else _field(kw, name))  # fmt: skip
        index = (draw(st.integers(0, N - 1)),) + ((draw(st.integers(0, D - 1)),)
                                                  if arr.ndim == 2 else ())  # fmt: skip
        arr[index] = draw(NON_FINITE)
        return kw | {name: arr}, name, InputError
    if kind == "shape":
        name = draw(st.sampled_from(["f", "volume", "h", "x0", "points"]))
        if name == "points":
            shape = draw(st.sampled_from([(N, 4), (N, 2, 1), (N, 0)]))
        else:
            shape = draw(st.sampled_from([(N - 1,), (N + 3,), (N, 2), (1, N)]))
        return kw | {name: np.ones(shape)}, name, InputError
    if kind == "non-positive":
        name = draw(st.sampled_from(["volume", "h"]))
        value = draw(st.sampled_from([0.0, -1e-3, -1.0]))
        if draw(st.booleans()):
            return kw | {name: value}, name, InputError
        arr = _field(kw, name)
        arr[draw(st.integers(0, N - 1))] = value
        return kw | {name: arr}, name, InputError
    if kind == "empty":
        return kw | {"points": np.zeros((0, D)), "f": np.zeros(0)}, "points", InputError
    if kind == "dimension":  # normals of another dimension than the points
        mask, _, values = kw["neumann"]
        k = int(mask.sum())
        bad = np.tile(np.eye(3)[:1], (k, 1)) if draw(st.booleans()) else np.ones((k, 1))
        return kw | {"neumann": (mask, bad, values[mask])}, "neumann normals", InputError
    if kind == "name":
        argument = draw(st.sampled_from(sorted(NAMES)))
        text = draw(st.text(min_size=1, max_size=12).filter(lambda s: s not in NAMES[argument]))
        return kw | {argument: text}, argument, UnknownNameError
    if kind == "setting":
        name, value = draw(st.sampled_from([
            ("rtol", math.nan), ("rtol", -1e-8), ("rtol", 1.0), ("rtol", math.inf),
            ("atol", -1.0), ("maxiter", 0), ("maxiter", -5), ("maxiter", 2.5),
        ]))  # fmt: skip
        return kw | {name: value}, name, InputError
    if kind == "mask":
        mask, values = kw["dirichlet"]
        bad = draw(st.sampled_from([np.array([N + 2]), np.ones(N + 1, dtype=bool)]))
        return kw | {"dirichlet": (bad, values)}, "dirichlet mask", InputError
    # density of the variable-density Laplacian
    value = draw(st.sampled_from([math.nan, 0.0, -2.0, "shape"]))
    rho = np.ones(N - 2) if value == "shape" else np.r_[np.ones(N - 1), value]
    return kw | {"laplacian": "variable_density", "density": rho}, "density", InputError


@SETTINGS
@given(corrupted_poisson())
def test_solve_poisson_names_the_bad_argument(case) -> None:
    kw, argument, cls = case
    with pytest.raises(cls) as info:
        solve_poisson(**kw)
    assert isinstance(info.value, InputError)
    message = str(info.value)
    assert argument in message, message
    if cls is UnknownNameError:
        assert all(name in message for name in NAMES[argument].names())


A = sp.csr_array(poisson((8, 8), format="csr"))
B = np.ones(64)


@st.composite
def corrupted_solve(draw):
    kind = draw(st.sampled_from(["A", "b", "x0", "name", "setting"]))
    args = dict(A=A, b=B)
    if kind == "A":
        bad = draw(st.sampled_from(["non-square", "non-finite", "empty"]))
        if bad == "non-square":
            return args | {"A": sp.csr_array(np.ones((4, 5)))}, "A"
        if bad == "empty":
            return args | {"A": sp.csr_array((0, 0))}, "A"
        M = A.copy()
        M.data[draw(st.integers(0, M.nnz - 1))] = draw(NON_FINITE)
        return args | {"A": M}, "A"
    if kind in ("b", "x0"):
        if draw(st.booleans()):
            v = np.ones(64)
            v[draw(st.integers(0, 63))] = draw(NON_FINITE)
        else:
            v = np.ones(draw(st.sampled_from([3, 65, 0])))
        return args | {kind: v}, kind
    if kind == "name":
        argument = draw(st.sampled_from(["method", "preconditioner"]))
        text = draw(st.text(min_size=1, max_size=10).filter(lambda s: s not in NAMES[argument]))
        return args | {argument: text}, argument
    name, value = draw(st.sampled_from([
        ("rtol", math.nan), ("rtol", 2.0), ("atol", math.inf), ("maxiter", 0),
        ("restart", 4), ("stagnation", 0), ("stagnation", 1.5),
    ]))  # fmt: skip
    return args | {name: value}, name


@SETTINGS
@given(corrupted_solve())
def test_solve_names_the_bad_argument(case) -> None:
    args, argument = case
    with pytest.raises(InputError) as info:
        solve(args.pop("A"), args.pop("b"), **args)
    assert argument in str(info.value), str(info.value)
