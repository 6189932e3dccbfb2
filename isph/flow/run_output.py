"""Run output: VTU frames indexed by a PVD series, checkpoints, and resuming a run.

:class:`RunOutput` is an observer of a :class:`~isph.flow.simulation.Simulation`
(``f(sim, record)``, called after every step): it writes a frame every
``every`` simulated seconds and a checkpoint every ``checkpoint_every``
simulated seconds (0: none), on the grid of times ``k * every``.  A run lands
on those times exactly when they are passed to the loop as stops
(:meth:`RunOutput.stops`; :class:`isph.flow.driver.Driver` does this).  Every file
is written atomically (:mod:`isph.io`), so a run killed at any moment leaves a
valid series of complete frames and its last complete checkpoints.

Layout of an output folder::

    particles.pvd                  the time series (open this in ParaView)
    frames/particles_000000.vtu    one frame per output time, every particle
    checkpoints/checkpoint_*.npz   the last `keep` (2) checkpoints
    solids/<name>.vtp              each solid's surface (scenes with solids)
    summary.json                   written by the driver / case scripts

Frame fields (:data:`FRAME_FIELDS`) are in the units of the scene, which are
SI-consistent: lengths in m give velocities in m/s, and with rho0 in kg/m^3
pressures in Pa.  :func:`resume` continues a run from its latest checkpoint.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..io import (
    FrameWriter,
    PVDSeries,
    atomic_write,
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from ..kernels import get_kernel
from ..neighbours import find_neighbours
from ..particles import ParticleSet
from .forces import surface_mesh
from .scene import Scene
from .simulation import Simulation, reached

__all__ = [
    "FRAME_FIELDS", "SERIES", "RunOutput", "frame_fields", "load_simulation", "particle_fields",
    "resume",
]  # fmt: skip

#: the folder of the solids' surfaces: ``<dir>/solids/<name>.vtp``
SOLIDS = "solids"
#: name of the frame series: ``<dir>/particles.pvd``, ``<dir>/frames/particles_*.vtu``
SERIES = "particles"
CHECKPOINTS = "checkpoints"

#: point-data arrays of a frame: name -> (meaning, unit in SI-consistent scene units)
FRAME_FIELDS = {
    "velocity": ("particle velocity (3 components; z = 0 in 2D)", "m/s"),
    "speed": ("|velocity|", "m/s"),
    "pressure": ("pressure", "Pa"),
    "density": ("density rho", "kg/m^3"),
    "mass": ("particle mass (per unit depth in 2D)", "kg (2D: kg/m)"),
    "volume": ("particle volume m / rho", "m^3 (2D: m^2)"),
    "kind": ("particle kind: 0 fluid, 1 wall (int8)", "-"),
    "wall": ("index of the wall side of a wall particle, -1 for fluid (int8)", "-"),
    "normal": ("outward normal of the fluid domain at wall particles", "-"),
    "neighbours": ("particles inside the kernel support, self excluded (int32)", "-"),
    "divergence": ("div u after the projection of the last step (0 off the fluid)", "1/s"),
    "id": ("the particle's index at the start (moving particles are re-sorted)", "-"),
    "free_surface": ("1 on the last step's surface particles (int8, free-surface scenes)", "-"),
    "spray": ("1 on the last step's spray, moved ballistically (int8, free-surface scenes)", "-"),
    "<extra>": ("every per-particle array of particles.extra, under its own name", "-"),
}

#: scene fields a checkpoint must match to be resumed (they fix the particles)
_GEOMETRY = ("dim", "dx", "domain", "fluid", "walls", "wall_layers", "kernel", "h_factor")
#: scene fields a resumed run may change without a warning
_FREE = ("time", "solver", "output")


def frame_fields(sim: Simulation, *, neighbours: bool = True) -> dict[str, np.ndarray]:
    """The point data of a frame of `sim` (see :data:`FRAME_FIELDS`)."""
    return particle_fields(sim.particles, neighbour_counts(sim) if neighbours else None)


def particle_fields(ps: ParticleSet, neighbours: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The point data of a frame from a particle set (see :data:`FRAME_FIELDS`), with
    the neighbour counts if given: the arrays, then every per-particle extra."""
    fields = {
        "velocity": ps.v,
        "speed": np.sqrt((ps.v**2).sum(axis=1)),
        "pressure": ps.p,
        "density": ps.rho,
        "mass": ps.m,
        "volume": ps.volume,
        "kind": ps.kind,
        "wall": ps.wall,
        "normal": ps.normal,
    }
    if neighbours is not None:
        fields["neighbours"] = neighbours
    for name, values in ps.extra.items():
        a = np.asarray(values)
        if a.shape[:1] == (ps.n,) and a.ndim <= 2 and name not in fields:
            fields[name] = a
    return fields


def neighbour_counts(sim: Simulation) -> np.ndarray:
    """Number of particles inside each particle's kernel support (self excluded)."""
    scene, ps = sim.scene, sim.particles
    periodic = sim.physics.periodic_axes(scene.dim)
    nl = find_neighbours(
        ps.x, scene.h, support=get_kernel(scene.kernel).support,
        periodic=periodic if periodic.any() else None,
        box=(scene.lo, scene.hi) if periodic.any() else None,
    )  # fmt: skip
    return (np.diff(nl.indptr) - 1).astype(np.int32)


def _grid_time(k: int, every: float) -> float:
    """k * every rounded to 12 digits (0.3, not 0.30000000000000004, in ParaView)."""
    return float(f"{k * every:.12g}")


def _grid_after(t: float, every: float) -> float:
    """The first output time k * every strictly after `t` (round-off tolerant)."""
    k = math.floor(t / every * (1 + 1e-12) + 1e-12) + 1
    while reached(t, _grid_time(k, every)):  # the 12-digit rounding fell back onto t
        k += 1
    return _grid_time(k, every)


def _on_grid(t: float, every: float) -> bool:
    k = round(t / every)
    return abs(k * every - t) <= 1e-12 * max(1.0, abs(t))


class RunOutput:
    """Frames and checkpoints of one run in `directory`; an observer of the simulation.

    Parameters
    ----------
    directory : str or os.PathLike
        Output folder (created).
    every : float
        Frame interval in simulated seconds; 0: no frames.
    checkpoint_every : float
        Checkpoint interval in simulated seconds; 0: only the checkpoints the
        driver writes at the end of a run or when it stops.
    keep : int
        Checkpoints kept (the newest ones).
    neighbours : bool
        Add the neighbour count to the frames (one neighbour search per frame).
    resume_time : float, optional
        Continue the series of an earlier run from this time (frames after it are
        dropped). Without it the folder is started afresh: an old series and old
        checkpoints in it are removed.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        every: float = 0.0,
        checkpoint_every: float = 0.0,
        *,
        keep: int = 2,
        neighbours: bool = True,
        resume_time: float | None = None,
    ) -> None:
        for name, value in (("every", every), ("checkpoint_every", checkpoint_every)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"{name} must be a finite number >= 0 (0: none); got {value!r}")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.checkpoint_dir = self.directory / CHECKPOINTS
        self.checkpoint_dir.mkdir(exist_ok=True)
        self.every, self.checkpoint_every = float(every), float(checkpoint_every)
        self.keep, self.neighbours = keep, neighbours
        pvd = self.directory / f"{SERIES}.pvd"
        continuing = resume_time is not None and pvd.is_file()
        if resume_time is None:
            for _, old in list_checkpoints(self.checkpoint_dir):
                old.unlink()
        self.frames: FrameWriter | None = None
        if self.every > 0:
            self.frames = FrameWriter(
                self.directory, SERIES, resume_time=resume_time if continuing else None
            )
        elif continuing:
            PVDSeries(self.directory, SERIES, resume_time=resume_time)  # drop later frames
        elif pvd.is_file():
            PVDSeries(self.directory, SERIES)  # deletes the old run's frames
            pvd.unlink()
        self.last_checkpoint: Path | None = latest_checkpoint(self.checkpoint_dir)
        #: the observers whose state each checkpoint keeps (:meth:`add_observers`)
        self._stateful: dict[str, Any] = {}
        #: the "observers" entry of the checkpoint this output resumed from ({} if none)
        self.resumed_observers: dict[str, Any] = {}
        self._next_frame = math.inf
        self._next_checkpoint = math.inf

    # --- schedule ---------------------------------------------------------------------

    @property
    def pvd_path(self) -> Path | None:
        """The series index, or None without frames."""
        return self.frames.pvd_path if self.frames else None

    @property
    def frame_times(self) -> list[float]:
        """Times of the frames indexed so far."""
        return self.frames.series.times if self.frames else []

    def stops(self, t0: float, t_end: float) -> list[float]:
        """Frame and checkpoint times in (t0, t_end): the times a run must land on."""
        times: set[float] = set()
        for every in (self.every, self.checkpoint_every):
            if every > 0:
                t = _grid_after(t0, every)
                while t < t_end and not reached(t, t_end):
                    times.add(t)
                    t = _grid_after(t, every)
        return sorted(times)

    def attach(self, sim: Simulation) -> RunOutput:
        """Observe `sim` from its current time: write the frame due now, if any, and
        the solids' surfaces (``solids/<name>.vtp``, once)."""
        if self.frames is not None and sim.scene.solids:
            self.write_surfaces(sim)
        if self.frames is not None:
            if _on_grid(sim.t, self.every):
                self.write_frame(sim)
            self._next_frame = _grid_after(sim.t, self.every)
        if self.checkpoint_every > 0:
            self._next_checkpoint = _grid_after(sim.t, self.checkpoint_every)
        if self not in sim.observers:
            sim.observers.append(self)
        return self

    def add_observers(self, sim: Simulation, observers: Iterable[Callable[..., None]]) -> None:
        """Attach `observers` to `sim` ahead of this output, so that a checkpoint holds
        the state after its own step.  Those with ``state() -> dict`` (JSON-able) and
        ``restore(dict)`` have their state stored in every checkpoint (by position
        among `observers`) and restored from the checkpoint this output resumed from:
        an observer that sums over the run survives a resume."""
        observers = list(observers)
        self._stateful = {str(k): o for k, o in enumerate(observers) if hasattr(o, "state")}
        for key, observer in self._stateful.items():
            if key in self.resumed_observers:
                observer.restore(self.resumed_observers[key])
        at = sim.observers.index(self) if self in sim.observers else len(sim.observers)
        sim.observers[at:at] = observers

    def __call__(self, sim: Simulation, record: object = None) -> None:
        """Observer: the frame and checkpoint due at the simulation's time."""
        if self.frames is not None and reached(sim.t, self._next_frame):
            self.write_frame(sim)
            self._next_frame = _grid_after(sim.t, self.every)
        if self.checkpoint_every > 0 and reached(sim.t, self._next_checkpoint):
            self.write_checkpoint(sim)
            self._next_checkpoint = _grid_after(sim.t, self.checkpoint_every)

    # --- writers ------------------------------------------------------------------------

    def write_frame(self, sim: Simulation) -> Path | None:
        """Write the frame of the current state (unless the series already reaches it)."""
        if self.frames is None:
            return None
        times = self.frames.series.times
        if times and times[-1] >= sim.t:
            return None
        fields = frame_fields(sim, neighbours=self.neighbours)
        return self.frames.write(sim.t, sim.particles.x, fields)

    def write_surfaces(self, sim: Simulation) -> list[Path]:
        """Each solid's surface as ``solids/<label>.vtp`` (ParaView opens it beside the
        particles; :func:`isph.flow.forces.surface_mesh`)."""
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter  # pyvista's VTK, on demand

        folder = self.directory / SOLIDS
        folder.mkdir(exist_ok=True)
        sc, out = sim.scene, []
        for k, solid in enumerate(sc.solids):
            path = folder / f"{solid.label(k).replace(' ', '_')}.vtp"
            with atomic_write(path) as tmp:
                writer = vtkXMLPolyDataWriter()  # pyvista's save picks a writer by suffix
                writer.SetFileName(str(tmp))
                writer.SetInputData(surface_mesh(solid.shape, sc.lo, sc.hi, sc.dx))
                writer.Write()
            out.append(path)
        return out

    def write_checkpoint(self, sim: Simulation) -> Path:
        """Checkpoint the full state (particles, t, steps, dt, records, cache, scene)."""
        arrays, meta = sim.state()
        meta["output"] = {
            "every": self.every,
            "checkpoint_every": self.checkpoint_every,
            "frames": len(self.frame_times),
        }
        if self._stateful:
            meta["observers"] = {k: o.state() for k, o in self._stateful.items()}
        path = checkpoint_path(self.checkpoint_dir, sim.steps)
        self.last_checkpoint = save_checkpoint(path, arrays, meta, keep=self.keep)
        return self.last_checkpoint

    def finish(self, sim: Simulation) -> None:
        """End of a run: the final frame (if frames are on) and a final checkpoint."""
        self.write_frame(sim)
        if self.last_checkpoint is None or self.last_checkpoint != checkpoint_path(
            self.checkpoint_dir, sim.steps
        ):
            self.write_checkpoint(sim)


# --- resuming ---------------------------------------------------------------------------


def _check_same_scene(stored: dict, scene: Scene, path: Path) -> None:
    """Refuse a scene whose particles differ from the checkpoint's; warn on other changes."""
    current = scene.to_dict()
    for key in _GEOMETRY:
        if stored.get(key) != current.get(key):
            raise InputError(
                f"checkpoint {path} was written by a different scene: {key} = "
                f"{stored.get(key)!r} there, {current.get(key)!r} here"
            )
    changed = [k for k in current if k not in (*_GEOMETRY, *_FREE) and stored.get(k) != current[k]]
    if changed:
        warnings.warn(
            f"resuming {path} with a scene that changed {', '.join(changed)}", stacklevel=4
        )


def load_simulation(path: str | os.PathLike[str], scene: Scene) -> Simulation:
    """A simulation of `scene` in the state of the checkpoint at `path`."""
    return _load(path, scene)[0]


def _load(path: str | os.PathLike[str], scene: Scene) -> tuple[Simulation, dict]:
    arrays, meta = load_checkpoint(path)
    _check_same_scene(meta.get("scene", {}), scene, Path(path))
    return Simulation.from_state(scene, arrays, meta), meta


def resume(
    directory: str | os.PathLike[str],
    scene: Scene,
    *,
    every: float | None = None,
    checkpoint_every: float | None = None,
    keep: int = 2,
    neighbours: bool = True,
) -> tuple[Simulation, RunOutput]:
    """Restore the run in `directory` from its latest checkpoint and continue its output.

    Frames of the series after the checkpoint's time are dropped (they belong to
    the part of the run that is computed again).  `every` and `checkpoint_every`
    default to those of the run that wrote the checkpoint (else the scene's).

    Returns
    -------
    (Simulation, RunOutput)
        The simulation at the checkpoint's time and the output attached to it.
    """
    path = latest_checkpoint(Path(directory) / CHECKPOINTS)
    if path is None:
        raise InputError(f"no checkpoint to resume in {directory} (looked in {CHECKPOINTS}/)")
    sim, meta = _load(path, scene)
    before = meta.get("output", {})
    out = RunOutput(
        directory,
        before.get("every", scene.output.every) if every is None else every,
        before.get("checkpoint_every", scene.output.checkpoint_every)
        if checkpoint_every is None
        else checkpoint_every,
        keep=keep,
        neighbours=neighbours,
        resume_time=sim.t,
    )
    out.resumed_observers = meta.get("observers", {})
    return sim, out.attach(sim)
