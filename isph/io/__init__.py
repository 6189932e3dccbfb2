"""Output and restart: VTU frames + PVD time series (ParaView), checkpoints, CSV tables.

Every file is written atomically (:mod:`isph.io.atomic`), so a run killed at any
moment leaves only complete files: the previous version or the new one.
"""

from .atomic import atomic_open, atomic_write, atomic_write_bytes, atomic_write_text
from .checkpoint import (
    checkpoint_path,
    latest_checkpoint,
    list_checkpoints,
    load_checkpoint,
    load_meta,
    save_checkpoint,
)
from .csv import append_csv, read_csv, write_csv
from .pvd import FrameWriter, PVDEntry, PVDSeries, read_pvd
from .vtu import read_frame, write_frame

__all__ = [
    "FrameWriter",
    "PVDEntry",
    "PVDSeries",
    "append_csv",
    "atomic_open",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "checkpoint_path",
    "latest_checkpoint",
    "list_checkpoints",
    "load_checkpoint",
    "load_meta",
    "read_csv",
    "read_frame",
    "read_pvd",
    "save_checkpoint",
    "write_csv",
    "write_frame",
]
