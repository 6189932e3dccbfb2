"""A ParaView time series (``.pvd``) indexing VTU frames by physical time.

The ``.pvd`` is a small XML "Collection" file listing ``<DataSet timestep=...
file=.../>`` entries; ParaView's PVD reader turns it into one time-dependent source.
:class:`PVDSeries` rewrites the whole file atomically after every frame, so a run
killed at any moment leaves a valid series holding every frame completed before the
kill. :class:`FrameWriter` adds frame naming (``frames/<name>_000042.vtu``) and
writing on top.

Times are stored with ``repr(float)`` (shortest exact round trip), so the times read
back equal the times given, bit for bit.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..errors import InputError
from .atomic import atomic_write_text, remove_stale_temporaries
from .vtu import write_frame

__all__ = ["FrameWriter", "PVDEntry", "PVDSeries", "read_pvd"]


@dataclass(frozen=True)
class PVDEntry:
    """One frame of a series: physical time and file path relative to the ``.pvd``."""

    time: float
    file: str


def read_pvd(path: str | os.PathLike[str]) -> list[PVDEntry]:
    """Parse a ``.pvd`` file into its entries, in file order."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"cannot read PVD file {path}: {exc}") from exc
    collection = root.find("Collection")
    if root.tag != "VTKFile" or root.get("type") != "Collection" or collection is None:
        raise InputError(f"{path} is not a VTK Collection (.pvd) file")
    entries = []
    for ds in collection.iter("DataSet"):
        timestep, file = ds.get("timestep"), ds.get("file")
        if timestep is None or file is None:
            raise InputError(f"{path}: a DataSet entry lacks 'timestep' or 'file'")
        try:
            entries.append(PVDEntry(float(timestep), file))
        except ValueError:
            raise InputError(f"{path}: timestep {timestep!r} is not a number") from None
    return entries


def _render_pvd(entries: list[PVDEntry]) -> str:
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    lines += [
        f'    <DataSet timestep="{e.time!r}" group="" part="0" file={quoteattr(e.file)}/>'
        for e in entries
    ]
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


class PVDSeries:
    """The ``<folder>/<name>.pvd`` index of a time series of frames.

    Parameters
    ----------
    folder : str or os.PathLike
        Directory holding the ``.pvd`` (created if missing). Frame paths are
        stored relative to it.
    name : str
        Series name; the index is ``<folder>/<name>.pvd``.
    resume_time : float, optional
        Continue an existing series: its entries with ``time <= resume_time`` are
        kept, later ones (frames of the run being resumed from an earlier
        checkpoint) are dropped from the index. Without it a new, empty series
        replaces any existing ``.pvd`` of that name. Either way the frame files
        the old index listed and the new one does not (if inside `folder`) are
        deleted once the new index is in place, so no stale frame of an abandoned
        run is left beside the series.
    """

    def __init__(
        self, folder: str | os.PathLike[str], name: str, *, resume_time: float | None = None
    ) -> None:
        if not isinstance(name, str) or not re.fullmatch(r"[\w.\-]+", name):
            raise InputError(
                f"name must be a non-empty file-name stem ([A-Za-z0-9_.-]); got {name!r}"
            )
        self.folder = Path(folder)
        self.name = name
        self.path = self.folder / f"{name}.pvd"
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.folder, self.path.name)
        if resume_time is None:
            old = read_pvd(self.path) if self.path.is_file() else []
            self._entries: list[PVDEntry] = []
        else:
            resume_time = float(resume_time)
            if not math.isfinite(resume_time):
                raise InputError(f"resume_time must be finite; got {resume_time!r}")
            if not self.path.is_file():
                raise InputError(
                    f"resume_time given but there is no series to resume at {self.path}"
                )
            old = read_pvd(self.path)
            self._entries = [e for e in old if e.time <= resume_time]
        self._write()
        # only once the index no longer lists them: the frames of the discarded part
        kept = {e.file for e in self._entries}
        self._delete_frames([e.file for e in old if e.file not in kept])

    def _delete_frames(self, files: list[str]) -> None:
        """Delete frame files (relative to the folder); never anything outside it."""
        root = self.folder.resolve()
        for file in files:
            frame = (self.folder / file).resolve()
            if frame.is_relative_to(root):
                with contextlib.suppress(FileNotFoundError):
                    frame.unlink()

    @property
    def entries(self) -> list[PVDEntry]:
        """The frames indexed so far (a copy)."""
        return list(self._entries)

    @property
    def times(self) -> list[float]:
        """The physical times indexed so far."""
        return [e.time for e in self._entries]

    def __len__(self) -> int:
        return len(self._entries)

    def check_next_time(self, time: float) -> float:
        """Return `time` as a float if it may be the next frame's time, else raise."""
        t = float(time)
        if not math.isfinite(t):
            raise InputError(f"time must be finite; got {time!r}")
        if self._entries and t <= self._entries[-1].time:
            raise InputError(
                f"time must increase strictly along the series: "
                f"got {t!r} after {self._entries[-1].time!r}"
            )
        return t

    def add(self, time: float, vtu_path: str | os.PathLike[str]) -> PVDEntry:
        """Index the (already written) frame `vtu_path` at physical `time`.

        Times must increase strictly (ParaView needs distinct time values). The
        ``.pvd`` is rewritten atomically before this returns.
        """
        t = self.check_next_time(time)
        vtu = Path(vtu_path)
        if not vtu.is_file():
            raise InputError(f"vtu_path {vtu} is not an existing file (write the frame first)")
        entry = PVDEntry(t, Path(os.path.relpath(vtu.resolve(), self.folder.resolve())).as_posix())
        self._entries.append(entry)
        try:
            self._write()
        except BaseException:
            self._entries.pop()
            raise
        return entry

    def _write(self) -> None:
        atomic_write_text(self.path, _render_pvd(self._entries))


_FRAME_INDEX = re.compile(r"_(\d+)\.vtu$")


class FrameWriter:
    """Write numbered frames and index them in a :class:`PVDSeries`.

    Frame ``k`` goes to ``<folder>/<subdir>/<name>_<k:06d>.vtu``; the index is
    ``<folder>/<name>.pvd``. With `resume_time` the series is continued (see
    :class:`PVDSeries`) and numbering resumes after the last kept frame.

    Examples
    --------
    >>> frames = FrameWriter("output/dam_break", "fluid")         # doctest: +SKIP
    >>> frames.write(0.0, x, {"velocity": v, "pressure": p})      # doctest: +SKIP
    """

    def __init__(
        self,
        folder: str | os.PathLike[str],
        name: str,
        *,
        resume_time: float | None = None,
        subdir: str = "frames",
        digits: int = 6,
    ) -> None:
        self.series = PVDSeries(folder, name, resume_time=resume_time)
        self.frames_dir = self.series.folder / subdir
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.frames_dir, f"{name}_*.vtu")
        self.digits = int(digits)
        self.next_index = 0
        if len(self.series):
            match = _FRAME_INDEX.search(self.series.entries[-1].file)
            self.next_index = int(match.group(1)) + 1 if match else len(self.series)

    @property
    def pvd_path(self) -> Path:
        """The series index file, ``<folder>/<name>.pvd``."""
        return self.series.path

    def frame_path(self, index: int) -> Path:
        """Where frame number `index` is written."""
        return self.frames_dir / f"{self.series.name}_{index:0{self.digits}d}.vtu"

    def write(
        self, time: float, points: object, point_data: Mapping[str, object] | None = None
    ) -> Path:
        """Write the frame at physical `time` and append it to the series.

        The VTU is complete on disk before the ``.pvd`` references it.
        """
        self.series.check_next_time(time)  # before writing: a rejected frame leaves no file
        path = write_frame(self.frame_path(self.next_index), points, point_data)
        self.series.add(time, path)
        self.next_index += 1
        return path
