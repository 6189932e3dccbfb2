"""Figures of a run's frames (the VTU series of :mod:`isph.flow.run_output`): a strip of
snapshots side by side and an animation.

Every frame of an animation, and every panel of a strip, is drawn on one
colour scale and one region (the range of the field over all the frames used,
the box around all their particles), so what changes from frame to frame is
the flow, not the axes.  The animation is a GIF written by Pillow (which
matplotlib ships with), frame by frame into the atomic temporary file; an
``.mp4`` path needs ``ffmpeg`` on the PATH.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import InputError
from ...flow.projection import StepRecord
from ...flow.records import records_from_columns
from ...flow.run_output import CHECKPOINTS
from ...io import write_csv
from ...io.checkpoint import latest_checkpoint, load_checkpoint
from .canvas import save_png, subplots
from .lines import plot_comparison, plot_energy
from .particles import ParticleFrame, load_frame, particle_figure, render_field, value_range

__all__ = ["animate", "plot_strip", "run_figures", "run_frames"]

#: the frame series of a run folder (isph.flow.run_output.SERIES)
SERIES = "particles"
ANIMATION_FORMATS = ("gif", "mp4")

TimeLabel = Callable[[float], str]


def _time_label(t: float) -> str:
    return f"t = {t:.3g}"


def run_frames(run_dir: str | os.PathLike[str]) -> list[tuple[float, Path]]:
    """(time, path of the .vtu) of every frame of the run in `run_dir`, in order."""
    from ...io import read_pvd

    pvd = Path(run_dir) / f"{SERIES}.pvd"
    if not pvd.is_file():
        raise InputError(
            f"{run_dir} holds no frame series ({pvd.name}); a run writes one with "
            "--output-every > 0"
        )
    entries = read_pvd(pvd)
    if not entries:
        raise InputError(f"the series {pvd} lists no frames")
    return [(e.time, pvd.parent / e.file) for e in entries]


def _frames(run_dir: str | os.PathLike[str], count: int | None = None) -> list[ParticleFrame]:
    """The run's frames (`count` of them, evenly spread from the first to the last)."""
    entries = run_frames(run_dir)
    if count is not None:
        if count < 1:
            raise InputError(f"count must be >= 1; got {count}")
        picks = np.unique(np.linspace(0, len(entries) - 1, count).round().astype(int))
        entries = [entries[k] for k in picks]
    return [load_frame(p, t) for t, p in entries]


def _common_view(
    frames: Iterable[ParticleFrame], field: str, fluid_only: bool | None
) -> tuple[tuple[float, float], tuple[np.ndarray, np.ndarray]]:
    """(colour range, box around what is drawn) over `frames`; `fluid_only` as in
    :func:`~isph.apps.figures.render_field` (None: walls hidden in 3D)."""
    frames = list(frames)
    walls = not (fluid_only if fluid_only is not None else frames[0].dim == 3)
    boxes = [f.bounds(walls) for f in frames]
    box = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    return value_range(frames, field), box


def plot_strip(
    run_dir: str | os.PathLike[str],
    path: str | os.PathLike[str] | None = None,
    *,
    field: str = "speed",
    count: int = 4,
    time_label: TimeLabel = _time_label,
    fluid_only: bool | None = None,
    cmap: str = "viridis",
    dpi: int = 100,
) -> Any:
    """`count` frames of a run side by side (first to last, evenly spread; all of them if
    it has fewer); a PNG if `path`.

    2D frames are drawn as particle discs (:func:`~isph.apps.figures.particle_figure`)
    with one colour bar; 3D frames are rendered (pyvista) and tiled.
    `time_label` titles each panel (default ``t = ...``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    frames = _frames(run_dir, count)
    titles = [time_label(f.time) for f in frames]
    if frames[0].dim == 2:
        fig = particle_figure(frames, field, titles=titles, cmap=cmap, dpi=dpi,
                              walls=not fluid_only)  # fmt: skip
    else:
        clim, box = _common_view(frames, field, fluid_only)
        images = [render_field(f, field, window_size=(480, 400), fluid_only=fluid_only,
                               cmap=cmap, clim=clim, title=title, bounds=box)
                  for f, title in zip(frames, titles, strict=True)]  # fmt: skip
        edge_to_edge = {"wspace": 0.0, "left": 0, "right": 1, "bottom": 0, "top": 1}
        fig, axes = subplots(1, len(images), size=(4.8 * len(images), 4.0), dpi=dpi,
                             squeeze=False, gridspec_kw=edge_to_edge)  # fmt: skip
        for ax, image in zip(axes[0], images, strict=True):
            ax.imshow(image)
            ax.set_axis_off()
    if path is not None:
        save_png(fig, path)
    return fig


def animate(
    run_dir: str | os.PathLike[str],
    field: str = "speed",
    path: str | os.PathLike[str] | None = None,
    *,
    fps: float = 4.0,
    time_label: TimeLabel = _time_label,
    fluid_only: bool | None = None,
    cmap: str = "viridis",
    dpi: int = 72,
) -> Path:
    """An animation of a run: one image per frame of its series, in order.

    Parameters
    ----------
    run_dir : str or os.PathLike
        A run folder (``particles.pvd`` and ``frames/``).
    field : str
        The colouring field (:func:`~isph.apps.figures.render_field`).
    path : str or os.PathLike, optional
        ``.gif`` (default ``<run_dir>/animation_<field>.gif``) or ``.mp4`` (needs
        ffmpeg).
    fps : float
        Frames per second.
    dpi : int
        2D: the frames' resolution (72: about 560 pixels wide for a square domain).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    entries = run_frames(run_dir)
    path = Path(path) if path is not None else Path(run_dir) / f"animation_{field}.gif"
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ANIMATION_FORMATS:
        raise InputError(f"an animation is a {' or '.join(ANIMATION_FORMATS)}; got {path.name}")
    if fps <= 0:
        raise InputError(f"fps must be > 0; got {fps}")
    ffmpeg = shutil.which("ffmpeg")
    if fmt == "mp4" and ffmpeg is None:
        raise InputError("writing an MP4 needs ffmpeg on the PATH (not found); write a .gif")
    clim, box = _common_view((load_frame(p, t) for t, p in entries), field, fluid_only)
    images = (
        render_field(load_frame(p, t), field, fluid_only=fluid_only, cmap=cmap, clim=clim,
                     bounds=box, title=f"{field}, {time_label(t)}", dpi=dpi)
        for t, p in entries
    )  # fmt: skip
    from ...io import atomic_write

    with atomic_write(path) as tmp:
        if fmt == "gif":
            _write_gif(tmp, images, fps)
        else:
            _write_mp4(tmp, images, fps, ffmpeg)
    return path


def _write_gif(path: Path, images: Iterable[np.ndarray], fps: float) -> None:
    from PIL import Image

    frames = (Image.fromarray(im) for im in images)
    first = next(frames)
    first.save(path, format="GIF", save_all=True, append_images=frames,
               duration=round(1000 / fps), loop=0)  # fmt: skip


def _write_mp4(path: Path, images: Iterable[np.ndarray], fps: float, ffmpeg: str) -> None:
    """H.264 through ffmpeg's stdin (raw RGB frames; odd sizes padded to even)."""
    images = iter(images)
    first = next(images)
    h, w = first.shape[:2]
    command = [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-vcodec", "libx264",
               "-pix_fmt", "yuv420p", "-f", "mp4", str(path)]  # fmt: skip
    with subprocess.Popen(command, stdin=subprocess.PIPE) as proc:
        assert proc.stdin is not None
        for image in (first, *images):
            proc.stdin.write(np.ascontiguousarray(image, dtype=np.uint8).tobytes())
        proc.stdin.close()
    if proc.returncode:
        raise InputError(f"ffmpeg failed (exit {proc.returncode}) writing {path}")


def run_figures(
    run_dir: str | os.PathLike[str],
    field: str = "speed",
    *,
    strip: int = 0,
    time_label: TimeLabel = _time_label,
    animation: str = "gif",
    fps: float = 4.0,
    records: list[StepRecord] | None = None,
) -> list[Path]:
    """The figures of a run's frames: ``animation_<field>.<animation>``, with
    `strip` > 0 ``strip_<field>.png`` (`strip` snapshots), and those of its records
    (default: the steps in the run's latest checkpoint): ``energy.png``, the energy
    books, and with solids ``forces.csv`` / ``forces.png``; the paths written.

    What the case scripts and ``isph figures RUN_DIR`` call.  A run without
    frames (``--output-every 0``) gets no frame figures, with a warning.
    """
    run_dir = Path(run_dir)
    paths: list[Path] = []
    try:
        run_frames(run_dir)
    except InputError as exc:
        warnings.warn(f"no figures of the frames: {exc}", stacklevel=2)
    else:
        paths.append(animate(run_dir, field, run_dir / f"animation_{field}.{animation}",
                             fps=fps, time_label=time_label))  # fmt: skip
        if strip > 0:
            paths.append(run_dir / f"strip_{field}.png")
            plot_strip(run_dir, paths[-1], field=field, count=strip, time_label=time_label)
    if records is None:
        latest = latest_checkpoint(run_dir / CHECKPOINTS)
        records = [] if latest is None else records_from_columns(load_checkpoint(latest)[0])
    if energy_figure(run_dir / "energy.png", records) is not None:
        paths.append(run_dir / "energy.png")
    paths += forces_outputs(run_dir, records)
    return paths


def forces_outputs(run_dir: Path, records: list[StepRecord]) -> list[Path]:
    """``forces.csv`` (t and every ``records.forces`` entry) and ``forces.png`` (each
    solid's force components against t) of a run with solids; [] without."""
    recs = [r for r in records if r.forces]
    if not recs:
        return []
    keys = sorted({k for r in recs for k in r.forces})
    t = np.array([r.t for r in recs])
    table = {"t": t, **{k: np.array([r.forces.get(k, np.nan) for r in recs]) for k in keys}}
    write_csv(run_dir / "forces.csv", table)
    curves = {k: (t, table[k]) for k in keys if ".moment" not in k}
    plot_comparison(run_dir / "forces.png", curves, {}, xlabel="t", ylabel="force on the solid",
                    title="forces of the fluid on the solids", dpi=120)  # fmt: skip
    return [run_dir / "forces.csv", run_dir / "forces.png"]


def energy_figure(path: str | os.PathLike[str], records: list[StepRecord]) -> Any:
    """The energy books of `records` relative to the start's |E| (absolute when E0 is
    0: a cavity at rest) at `path`; None (nothing written) without books."""
    first = next((r for r in records if r.energy), None)
    if first is None:
        return None
    e0 = abs(first.energy["start"])
    title = "energy books" + (" (relative to the start)" if e0 else "")
    return plot_energy(path, records, scale=e0 or 1.0, title=title)
