"""Tiny scenes (dx = 1/16, a few hundred particles) shared by the run-output tests."""

from __future__ import annotations

import math

import numpy as np

from isph.apps.scenes.taylor_green import exact_velocity
from isph.flow.scene import FluidBlock, Scene, TimeSettings

DX = 1 / 16
NU_TG = 0.01


def taylor_green_velocity(x: np.ndarray) -> np.ndarray:
    """u = -cos(2 pi x) sin(2 pi y), v = sin(2 pi x) cos(2 pi y): the vortex at t = 0."""
    return exact_velocity(x, 0.0, re=1.0)


def taylor_green(t_end: float = 0.2) -> Scene:
    """Doubly periodic Taylor-Green vortices in the unit square (256 fluid particles)."""
    return Scene(
        name="taylor_green", dim=2, dx=DX, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        effects={"viscosity": {"nu": NU_TG}, "periodic": {"axes": ["x", "y"]}},
        initial_velocity=taylor_green_velocity, time=TimeSettings(t_end=t_end),
    )  # fmt: skip


def poiseuille(t_end: float = 0.1) -> Scene:
    """Body-force driven channel between walls y = 0 and y = 1, periodic in x."""
    return Scene(
        name="poiseuille", dim=2, dx=DX, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("y-", "y+"),
        effects={"viscosity": {"nu": 0.1}, "gravity": {"g": (1.0, 0.0)},
                 "periodic": {"axes": ["x"]}},
        time=TimeSettings(t_end=t_end),
    )  # fmt: skip


def lid_speed(t: float) -> np.ndarray:
    """An oscillating lid: the wall velocity depends on time (restart must not reset it)."""
    return np.array([math.cos(4 * math.pi * t), 0.0])


def oscillating_lid(t_end: float = 0.1) -> Scene:
    """Closed cavity whose lid slides back and forth (Lagrangian, shifted and relaxed)."""
    return Scene(
        name="oscillating_lid", dim=2, dx=DX, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("x-", "x+", "y-", "y+"),
        effects={"viscosity": {"nu": 0.05}, "moving_walls": {"velocity": {"y+": lid_speed}},
                 "shifting": {}, "density_relaxation": {}},
        time=TimeSettings(t_end=t_end),
    )  # fmt: skip


def channel_inflow(x: np.ndarray, t: float) -> np.ndarray:
    """The parabolic profile u = 4 y (1 - y) entering the open channel."""
    return np.c_[4.0 * x[:, 1] * (1.0 - x[:, 1]), np.zeros(len(x))]


def open_channel(t_end: float = 0.2) -> Scene:
    """A channel fed at x = 0 and drained at x = 1 (open boundaries: particles enter,
    leave and are parked; restart must keep the exchange)."""
    return Scene(
        name="open_channel", dim=2, dx=DX, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))], walls=("y-", "y+"),
        effects={"viscosity": {"nu": 0.05}, "shifting": {},
                 "open_boundaries": {"inflow": {"side": "x-", "velocity": channel_inflow},
                                     "outflow": {"side": "x+"}}},
        initial_velocity=lambda x: channel_inflow(x, 0.0), time=TimeSettings(t_end=t_end),
    )  # fmt: skip


SCENES = {
    "taylor_green": taylor_green,
    "poiseuille": poiseuille,
    "oscillating_lid": oscillating_lid,
    "open_channel": open_channel,
}
