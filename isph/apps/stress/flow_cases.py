"""The simulator under stress: tanks at rest, dam breaks onto a dry and a wet
floor, a nearly inviscid vortex at the default cfl and at the largest accepted,
the lid-driven cavity at Re 3200, time steps forced past their limits, and an
inviscid standing wave against linear theory (full size only).

Each row runs :class:`isph.flow.simulation.Simulation` on a scene built here (tanks
with or without a floor layer, a vortex started from the exact Taylor-Green
velocity of :mod:`isph.apps.scenes.taylor_green` without the case's jitter) and
checks the run against what must hold exactly: a fluid at rest stays at rest
with the hydrostatic pressure, no particle leaves a closed tank, every pressure
solve converges, the state stays finite, kinetic energy without forcing never
grows.  Quick sizes run in CI; the full sizes are the stress issue's
(100 sqrt(H / g) for the tanks, a dam break to T = 8).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ...errors import InputError, SolverBreakdownError
from ...flow.driver import Driver
from ...flow.run_output import CHECKPOINTS, RunOutput, resume
from ...flow.scene import MAX_CFL, FluidBlock, Scene, TimeSettings
from ...flow.simulation import Simulation
from ...io import latest_checkpoint, load_meta
from ..scenes import cavity, standing_wave, taylor_green
from .base import Measurement, hard_case

G, RHO = 9.81, 1000.0
CHECKPOINT_EVERY = 1.0  # simulated time between a resumable row's checkpoints


def tank(dim: int, nx: int, t_end: float, layer: float | None = None,
         column: bool = False) -> Scene:  # fmt: skip
    """A tank with walls below and around, gravity and a free surface.

    ``column=False``: a tank 1 wide filled to depth 1 at rest in hydrostatic
    equilibrium.  ``column=True``: a column 1 wide and 2 high at the left of a
    tank 4 wide (a dam break), over a floor layer of depth `layer` (None: dry).
    Lengths in units of the column width; nx particles across it.
    """
    width = 4.0 if column else 1.0
    top = 2.0 if column else 1.0
    across = () if dim == 2 else (0.5 if column else 1.0,)
    lo = (0.0,) * dim
    blocks = [FluidBlock(lo, (1.0 if column else width, *across, top))]
    if layer:
        blocks.append(FluidBlock((1.0,) + (0.0,) * (dim - 1), (width, *across, layer)))
    walls = ("x-", "x+", "y-") if dim == 2 else ("x-", "x+", "y-", "y+", "z-")

    def at_rest(x: np.ndarray) -> np.ndarray:
        depth = np.where(x[:, 0] < 1.0, top, layer or top) if column else top
        return RHO * G * np.maximum(depth - x[:, -1], 0.0)

    return Scene(
        name="stress_tank", dim=dim, dx=1.0 / nx, rho0=RHO,
        domain=(lo, (width, *across, 1.5 * top)), fluid=blocks, walls=walls,
        effects={"gravity": {"g": (0.0,) * (dim - 1) + (-G,)}, "viscosity": {"nu": 1e-6},
                 "free_surface": {}, **({"shifting": {"A": 4.0}} if column else {})},
        time=TimeSettings(t_end=t_end, cfl=0.15, force=0.05),
        initial_pressure=at_rest,
    )  # fmt: skip


@dataclass
class RunWatch:
    """Observer: largest fluid speed, kinetic-energy history, unconverged solves and
    the fluid particles found outside the tank's walls."""

    lo: np.ndarray
    hi: np.ndarray
    max_speed: float = 0.0
    unconverged: int = 0
    outside: int = 0
    energy: list[float] = field(default_factory=list)  # [0]: the initial state, then each step
    resumed_at: list[float] = field(default_factory=list)  # times the run continued from

    def state(self) -> dict[str, object]:
        """What the watch has summed so far (for a checkpoint; the box is not state)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("lo", "hi")}

    def restore(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state` (of the checkpoint a run resumes from)."""
        for name, value in state.items():
            setattr(self, name, value)

    def __call__(self, sim: Simulation, record) -> None:
        ps = sim.particles
        x = ps.x[ps.fluid]
        self.max_speed = max(self.max_speed, ps.max_speed(ps.fluid))
        self.energy.append(record.kinetic_energy)
        self.unconverged += not record.converged
        out = (x < self.lo - 1e-12).any(axis=1) | (x > self.hi + 1e-12).any(axis=1)
        self.outside = max(self.outside, int(out.sum()))


def _continues(directory: Path, scene: Scene) -> bool:
    """Whether `directory` holds a watched run of `scene` to continue (the same scene
    but for its end time; another scene's run, e.g. of older defaults, is started
    afresh, its checkpoints removed)."""
    path = latest_checkpoint(directory / CHECKPOINTS)
    if path is None:
        return False
    meta = load_meta(path)
    stored, current = meta.get("scene", {}), json.loads(json.dumps(scene.to_dict()))
    for d in (stored, current):
        d.get("time", {}).pop("t_end", None)
    return stored == current and "0" in meta.get("observers", {})  # the watch's sums


def _run(scene: Scene, open_top: bool = True, watch_type: type[RunWatch] = RunWatch,
         directory: Path | None = None) -> tuple[Simulation, RunWatch]:  # fmt: skip
    """Run `scene` watched.

    With `directory` the run checkpoints there every CHECKPOINT_EVERY (the watch's
    sums in each checkpoint) and continues from the folder's last checkpoint if
    it has one; an unconverged solve then stops the run (SolverBreakdownError).
    """
    hi = np.array(scene.hi, dtype=float)
    if open_top:
        hi[-1] = np.inf  # a splash may rise above the domain box; it may not leave sideways
    watch = watch_type(np.array(scene.lo, dtype=float), hi)
    out, resumed = None, directory is not None and _continues(Path(directory), scene)
    if resumed:
        sim, out = resume(directory, scene, every=0.0, checkpoint_every=CHECKPOINT_EVERY)
    else:
        sim = Simulation(scene)
        watch.energy.append(sim.particles.kinetic_energy())
        if directory is not None:
            out = RunOutput(directory, 0.0, CHECKPOINT_EVERY)
    if out is None:
        sim.observers.append(watch)
        sim.run()
        return sim, watch
    out.add_observers(sim, [watch])  # restores the watch's sums on resume
    if resumed:
        watch.resumed_at.append(sim.t)
    Driver(sim, out, progress=False, fallback=None).run()
    return sim, watch


def _at_rest(dim: int, quick: bool) -> Measurement:
    nx = (8 if dim == 2 else 4) if quick else (10 if dim == 2 else 5)
    periods = (20 if dim == 2 else 10) if quick else 100
    scene = tank(dim, nx, periods * math.sqrt(1.0 / G))
    sim, watch = _run(scene)
    ps = sim.particles
    f = ps.fluid
    p_err = np.abs(ps.p[f] - RHO * G * (1.0 - ps.x[f, -1])).max() / (RHO * G)
    speed = watch.max_speed / math.sqrt(G)
    ok = speed < 1e-3 and p_err < 1e-2 and watch.unconverged == 0 and watch.outside == 0
    return Measurement(
        f"nx {nx}, t = {periods} sqrt(H/g), {sim.steps} steps: max speed {speed:.1e} "
        f"sqrt(gH), pressure error {p_err:.1e} rho g H, {watch.unconverged} unconverged",
        bool(ok),
    )


@hard_case("tank at rest, 2D", "simulator",
           "a tank at rest, nx 10, for 100 sqrt(H/g) (quick: nx 8, 20): max speed < 1e-3 "
           "sqrt(gH), pressure within 1e-2 rho g H of hydrostatic, solves converged")  # fmt: skip
def rest_2d(quick: bool) -> Measurement:
    return _at_rest(2, quick)


@hard_case("tank at rest, 3D", "simulator",
           "the same in 3D (nx 5; quick: nx 4, 10 sqrt(H/g))")  # fmt: skip
def rest_3d(quick: bool) -> Measurement:
    return _at_rest(3, quick)


def _dam_break(layer: float | None, quick: bool) -> Measurement:
    nx = 8 if quick else 20
    t_T = 4.0 if quick else 8.0  # T = t sqrt(2 g / L)
    scene = tank(2, nx, t_T * math.sqrt(1.0 / (2 * G)), layer=layer, column=True)
    sim, watch = _run(scene)
    ps = sim.particles
    finite = bool(np.isfinite(ps.v).all() and np.isfinite(ps.p).all())
    p_max = float(np.abs(ps.p[ps.fluid]).max() / (RHO * G * 2.0))
    ok = finite and watch.outside == 0 and watch.unconverged == 0
    return Measurement(
        f"nx {nx} to T = {t_T:g}, {sim.steps} steps: {watch.outside} particles outside, "
        f"{watch.unconverged} unconverged solves, finite {finite}, final max |p| "
        f"{p_max:.2f} rho g 2L",
        ok,
    )


@hard_case("dam break, dry floor", "simulator",
           "a dam break through the impact and the overturning jet to T = 8 (quick: nx 8, "
           "T = 4): no particle leaves the tank, every solve converged, finite")  # fmt: skip
def dam_dry(quick: bool) -> Measurement:
    return _dam_break(None, quick)


@hard_case("dam break, wet floor", "simulator",
           "the same onto a layer 0.1 of the column height deep (film pressures at the "
           "toe): no particle leaves the tank, every solve converged, finite")  # fmt: skip
def dam_wet(quick: bool) -> Measurement:
    return _dam_break(0.2, quick)


def _vortex(nx: int, re: float, t_end: float) -> Scene:
    def velocity(x: np.ndarray) -> np.ndarray:
        return taylor_green.exact_velocity(x, 0.0, re)

    return Scene(
        name="stress_vortex", dim=2, dx=1.0 / nx, domain=((0.0, 0.0), (1.0, 1.0)),
        fluid=[FluidBlock((0.0, 0.0), (1.0, 1.0))],
        effects={"viscosity": {"nu": 1.0 / re}, "periodic": {"axes": ["x", "y"]},
                 "shifting": {"A": 6.0, "max_shift": 0.25, "speed": "local"}},
        initial_velocity=velocity, time=TimeSettings(t_end=t_end),
    )  # fmt: skip


def _inviscid_vortex(cfl: float, quick: bool) -> Measurement:
    nx, t_end = (16, 0.5) if quick else (50, 2.0)
    scene = _vortex(nx, 1e5, t_end)
    scene.time.cfl = cfl
    sim, watch = _run(scene, open_top=False)
    e = np.array(watch.energy)
    finite = bool(np.isfinite(sim.particles.v).all())
    grow = float(e.max() / e[0] - 1.0)
    ok = finite and watch.unconverged == 0 and grow <= 1e-9
    return Measurement(
        f"nx {nx}, t = {t_end:g}, {sim.steps} steps: finite {finite}, {watch.unconverged} "
        f"unconverged, max energy / initial - 1 = {grow:.1e}, final {e[-1] / e[0]:.3f}",
        ok,
    )


VORTEX = (
    "Taylor-Green at Re 1e5 (shifting, periodic) to t = 2 (quick: nx 16, t = 0.5): "
    "finite, every solve converged, kinetic energy never above its initial value"
)


@hard_case("nearly inviscid vortex, default cfl", "simulator", f"{VORTEX}; cfl 0.25")
def vortex_default(quick: bool) -> Measurement:
    return _inviscid_vortex(TimeSettings.cfl, quick)


@hard_case("nearly inviscid vortex, cfl limit", "simulator",
           f"{VORTEX}; cfl {MAX_CFL:g}, the largest a scene accepts")  # fmt: skip
def vortex_limit(quick: bool) -> Measurement:
    return _inviscid_vortex(MAX_CFL, quick)


@dataclass
class Regularity(RunWatch):
    """:class:`RunWatch` of a cavity run, adding the smallest distance between two
    particles over dx (every `every` steps, a k-d tree over all particles) and the
    largest abs(div u) after the projection over U / dx (U = L = 1)."""

    every: int = 25
    min_gap: float = math.inf
    max_div: float = 0.0

    def __call__(self, sim: Simulation, record) -> None:
        super().__call__(sim, record)
        ps, dx = sim.particles, sim.scene.dx
        self.max_div = max(self.max_div, record.max_div * dx)
        if sim.steps % self.every == 0:
            gap = cKDTree(ps.x).query(ps.x[ps.fluid], k=2)[0][:, 1].min()
            self.min_gap = min(self.min_gap, float(gap) / dx)


@hard_case("cavity, Re 3200", "simulator",
           "the Lagrangian lid-driven cavity at Re 3200, nx 100 to t = 100 (quick: nx 25, "
           "t = 5): finite, every solve converged, kinetic energy below rho U^2 L^2 / 2 (all "
           "the fluid at the lid's speed), fluid speed below 1.5 U, no two particles closer "
           "than 0.05 dx, max abs(div u) after the projection below 0.2 U / dx",
           resumable=True)  # fmt: skip
def cavity_3200(quick: bool, directory: Path | None = None) -> Measurement:
    nx, t_end = (25, 5.0) if quick else (100, 100.0)
    scene = cavity.make_scene(nx, 3200.0, t_end)
    try:
        sim, watch = _run(scene, open_top=False, watch_type=Regularity, directory=directory)
    except SolverBreakdownError as exc:  # only with a directory; without, counted below
        return Measurement(f"nx {nx}: stopped, {exc}", False)
    energy = 2.0 * max(watch.energy) / scene.rho0  # over rho U^2 L^2 / 2
    finite = bool(np.isfinite(sim.particles.v).all())
    ok = (finite and watch.unconverged == 0 and energy < 1.0
          and watch.max_speed < 1.5 and watch.min_gap > 0.05
          and watch.max_div < 0.2)  # fmt: skip
    return Measurement(
        f"nx {nx}, t = {t_end:g}, {sim.steps} steps: finite {finite}, {watch.unconverged} "
        f"unconverged, max energy {energy:.3g} rho U^2 L^2 / 2, max speed "
        f"{watch.max_speed:.3g} U, min distance {watch.min_gap:.3f} dx, max abs(div u) "
        f"{watch.max_div:.2g} U / dx"
        + "".join(f"; continued from a checkpoint at t = {t:.4g}" for t in watch.resumed_at),
        ok,
    )


@hard_case("time step above the limit", "simulator",
           f"a scene with cfl above {MAX_CFL:g} or a viscous or force factor above 1 is "
           "refused before the run, naming the setting")  # fmt: skip
def dt_refused(quick: bool) -> Measurement:
    seen = []
    for key, value in (("cfl", 0.6), ("viscous", 2.0), ("force", 2.0)):
        scene = _vortex(8, 100.0, 0.1)
        setattr(scene.time, key, value)
        try:
            Simulation(scene)
        except InputError as exc:
            seen.append(f"scene.time.{key}" in str(exc))
        else:
            seen.append(False)
    return Measurement(f"refused naming the setting: {seen}", all(seen))


@hard_case("standing wave, inviscid", "simulator",
           "the standing wave (cases/standing_wave.py) at nx 40 for 10 periods, inviscid: "
           "period within 1 % of linear theory, amplitude within 2 % of its start, energy "
           "within 0.1 % of E0 (issue 26)", full_only=True)  # fmt: skip
def wave_inviscid(quick: bool) -> Measurement:
    sim = Simulation(standing_wave.make_scene(40, 10.0))
    log = standing_wave.WaveLog()
    sim.observers.append(log)
    sim.run()
    v = standing_wave.validate(sim, log)
    e0 = sim.records[0].energy["start"]
    rise = v["energy_max_rise"] * standing_wave.wave_energy() / e0
    ok = abs(v["period_error"]) < 0.01 and abs(v["amplitude_end"] - 1) < 0.02 and rise < 1e-3
    return Measurement(
        f"nx 40, 10 periods, {sim.steps} steps: period {100 * v['period_error']:+.2f} %, "
        f"amplitude {v['amplitude_end']:.3f} of the start (drift {v['drift_end']:+.3f}), "
        f"energy rise {100 * rise:.3f} % of E0",
        bool(ok),
    )
