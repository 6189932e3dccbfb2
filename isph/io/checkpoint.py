"""Checkpoints: the complete state of a run in one ``.npz``, restored bit for bit.

A checkpoint is an uncompressed NumPy ``.npz`` archive holding the state arrays
(stored with their exact dtype and bytes) plus one ``__meta__`` entry: UTF-8 JSON
with a format tag and the caller's ``meta`` dict (t, dt, step, the scene
description, ...). JSON floats are written with ``repr`` and so round-trip exactly.
Nothing is pickled; loading uses ``allow_pickle=False``.

Files are written atomically (:mod:`isph.io.atomic`): a run killed while saving
keeps its previous checkpoint. Retention (`keep`) deletes older checkpoints only
after the new one is safely in place.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .atomic import atomic_open, remove_stale_temporaries

__all__ = [
    "CHECKPOINT_FORMAT",
    "checkpoint_path",
    "latest_checkpoint",
    "list_checkpoints",
    "load_checkpoint",
    "load_meta",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "isph-checkpoint"
_FORMAT_VERSION = 1
_META_KEY = "__meta__"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*")


def checkpoint_path(folder: str | os.PathLike[str], step: int, prefix: str = "checkpoint") -> Path:
    """The conventional file name of the checkpoint of `step`: ``<prefix>_<step:09d>.npz``."""
    return Path(folder) / f"{prefix}_{int(step):09d}.npz"


def _json_default(value: object) -> object:
    """Let numpy scalars into the meta JSON; refuse arrays (they belong in `arrays`)."""
    if isinstance(value, np.generic) and not isinstance(value, np.ndarray):
        return value.item()
    if isinstance(value, np.ndarray):
        raise TypeError("numpy arrays belong in `arrays`, not in `meta`")
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _encode_meta(meta: Mapping[str, Any]) -> np.ndarray:
    if not isinstance(meta, Mapping):
        raise InputError(f"meta must be a dict; got {type(meta).__name__}")
    if not isinstance(meta.get("step"), int | np.integer) or isinstance(meta.get("step"), bool):
        raise InputError(
            f"meta['step'] must be an integer (the time-step number); got {meta.get('step')!r}"
        )
    for key, value in meta.items():
        try:
            json.dumps({key: value}, default=_json_default, allow_nan=True)
        except (TypeError, ValueError) as exc:
            raise InputError(f"meta[{key!r}] cannot be stored as JSON: {exc}") from exc
    doc = {"format": CHECKPOINT_FORMAT, "version": _FORMAT_VERSION, "meta": dict(meta)}
    text = json.dumps(doc, default=_json_default, allow_nan=True, sort_keys=True)
    return np.frombuffer(text.encode("utf-8"), dtype=np.uint8)


def _check_arrays(arrays: Mapping[str, object]) -> dict[str, np.ndarray]:
    if not isinstance(arrays, Mapping):
        raise InputError(f"arrays must be a dict name -> ndarray; got {type(arrays).__name__}")
    out = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not _NAME.fullmatch(name) or name == _META_KEY:
            raise InputError(
                f"arrays key {name!r} must be an identifier-like string "
                f"([A-Za-z_][A-Za-z0-9_.-]*), not {_META_KEY!r}"
            )
        a = np.asarray(value)
        if a.dtype.hasobject:
            raise InputError(
                f"arrays[{name!r}] has dtype object; checkpoints store numeric arrays only"
            )
        out[name] = a
    return out


def save_checkpoint(
    path: str | os.PathLike[str],
    arrays: Mapping[str, object],
    meta: Mapping[str, Any],
    *,
    keep: int | None = None,
) -> Path:
    """Write a checkpoint atomically, then optionally prune older ones.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.npz`` file; its directory must exist.
    arrays : dict of str to ndarray
        The state (positions, velocities, pressure, kinds, ...). Stored with their
        dtype and shape unchanged.
    meta : dict
        JSON-able description: must hold an integer ``"step"``; typically also
        ``"t"``, ``"dt"`` and the scene as a dict. Numpy scalars are accepted.
    keep : int, optional
        Retention: after the new file is in place, keep it and the ``keep - 1``
        checkpoints of the same folder with the largest smaller steps; delete the
        rest (older ones, and any with a step >= this one, left by an abandoned run
        that was resumed from an earlier checkpoint). ``None`` deletes nothing.

    Returns
    -------
    pathlib.Path
        The checkpoint written.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise InputError(f"path must end in '.npz'; got {path}")
    if keep is not None and (isinstance(keep, bool) or not isinstance(keep, int) or keep < 1):
        raise InputError(f"keep must be an integer >= 1 or None; got {keep!r}")
    data = _check_arrays(arrays)
    encoded_meta = _encode_meta(meta)
    with atomic_open(path, "wb") as f:
        # a file object: np.savez would otherwise append '.npz' to the temporary name
        np.savez(f, **data, **{_META_KEY: encoded_meta})
    if keep is not None:
        _prune(path, int(meta["step"]), keep)
    return path


def _prune(current: Path, step: int, keep: int) -> None:
    """Delete the checkpoints of `current`'s folder that `keep` does not retain."""
    same = current.resolve()
    others = [(s, p) for s, p in list_checkpoints(current.parent) if p.resolve() != same]
    older = sorted((sp for sp in others if sp[0] < step), key=lambda sp: sp[0], reverse=True)
    retained = {p for _, p in older[: keep - 1]}
    for _, p in others:
        if p not in retained:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    remove_stale_temporaries(current.parent, "*.npz")


def _read_meta_document(archive: np.lib.npyio.NpzFile, path: Path) -> dict[str, Any]:
    if _META_KEY not in archive.files:
        raise InputError(f"{path} is not an isph checkpoint (no {_META_KEY} entry)")
    doc = json.loads(archive[_META_KEY].tobytes().decode("utf-8"))
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path} is not an isph checkpoint (format tag missing)")
    if doc.get("version") != _FORMAT_VERSION:
        raise InputError(
            f"{path} has checkpoint format version {doc.get('version')!r}; "
            f"this isph reads version {_FORMAT_VERSION}"
        )
    return doc["meta"]


def _open(path: str | os.PathLike[str]) -> tuple[Path, np.lib.npyio.NpzFile]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"checkpoint {path} does not exist")
    try:
        return path, np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"cannot read checkpoint {path}: {exc}") from exc


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Returns
    -------
    arrays : dict of str to ndarray
        Exactly the arrays saved (same dtype, shape and bytes).
    meta : dict
        The meta dict (JSON round trip: tuples come back as lists).
    """
    path, archive = _open(path)
    with archive:
        meta = _read_meta_document(archive, path)
        arrays = {name: archive[name] for name in archive.files if name != _META_KEY}
    return arrays, meta


def load_meta(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read only the meta dict of a checkpoint (the arrays are not loaded)."""
    path, archive = _open(path)
    with archive:
        return _read_meta_document(archive, path)


def list_checkpoints(folder: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """All readable checkpoints in `folder` as ``(step, path)``, sorted by step.

    The step is read from each file's meta, not its name. ``.npz`` files that are
    not isph checkpoints are skipped with a warning.
    """
    found = []
    for p in sorted(Path(folder).glob("*.npz")):
        if p.name.startswith("."):
            continue
        try:
            found.append((int(load_meta(p)["step"]), p))
        except (InputError, KeyError, TypeError, ValueError) as exc:
            warnings.warn(f"skipping {p}: {exc}", stacklevel=2)
    return sorted(found, key=lambda sp: (sp[0], sp[1].name))


def latest_checkpoint(folder: str | os.PathLike[str]) -> Path | None:
    """The checkpoint with the largest step in `folder`, or None if there is none."""
    if not Path(folder).is_dir():
        return None
    found = list_checkpoints(folder)
    return found[-1][1] if found else None
