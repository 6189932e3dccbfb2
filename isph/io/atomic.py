"""Atomic file replacement: a file is either the old version or the new one, never half.

Every writer in :mod:`isph.io` goes through :func:`atomic_write`: the content goes
to a temporary file in the destination's own directory (``os.replace`` is only
atomic within one file system), the temporary file is flushed to disk with
``fsync``, renamed onto the final name with ``os.replace`` and the directory entry
is synced too. A run killed at any moment therefore leaves either the previous
file or the complete new one, plus at worst a stray hidden temporary file that
:func:`remove_stale_temporaries` can clean up.

References: POSIX ``rename(2)``; the "write, fsync, rename, fsync directory"
protocol described in the SQLite and ext4 documentation on durable writes.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from ..errors import InputError

__all__ = [
    "TEMP_MARKER",
    "atomic_open",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "remove_stale_temporaries",
]

#: Temporary files are named ``.<final name><TEMP_MARKER><random hex>``: hidden,
#: and never ending in the final suffix, so globs such as ``*.vtu`` skip them.
TEMP_MARKER = ".tmp-"


def _temporary_sibling(path: Path) -> Path:
    """Create (exclusively) and return an empty temporary file next to `path`."""
    for _ in range(100):
        tmp = path.with_name(f".{path.name}{TEMP_MARKER}{secrets.token_hex(6)}")
        try:
            # 0o666 filtered by the umask: the final file gets the usual permissions
            # (mkstemp would give 0o600).
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(f"could not create a temporary file next to {path}")  # pragma: no cover


def _fsync(path: Path) -> None:
    """Flush a file's data, or a directory's entries (a rename), to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it atomically becomes `path`.

    The caller writes the complete content to the yielded path (with any library:
    meshio, numpy, open()). When the block exits normally the temporary file is
    fsynced and renamed onto `path`; if the block raises, the temporary file is
    removed and `path` is left exactly as it was.

    Parameters
    ----------
    path : str or os.PathLike
        Final destination. Its parent directory must exist.

    Yields
    ------
    pathlib.Path
        The temporary file (already created, empty) in the same directory.
    """
    final = Path(path)
    if not final.parent.is_dir():
        raise FileNotFoundError(f"directory {final.parent} does not exist (writing {final})")
    tmp = _temporary_sibling(final)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    if os.name == "posix":  # Windows cannot open a directory to sync it
        _fsync(final.parent)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str], mode: str = "wb", **open_kwargs: object
) -> Iterator[IO]:
    """``open()`` for writing whose result appears at `path` only when complete.

    `mode` must be a write mode (``"w"``, ``"wb"``, ...). Extra keyword arguments
    go to :func:`open`.
    """
    if not mode.startswith("w"):
        raise InputError(f"mode must be a write mode ('w', 'wb', ...); got {mode!r}")
    with atomic_write(path) as tmp, open(tmp, mode, **open_kwargs) as f:  # type: ignore[call-overload]
        yield f


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Atomically replace `path` with `data`; return the final path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Atomically replace `path` with `text` (newlines written as given)."""
    with atomic_open(path, "w", encoding=encoding, newline="") as f:
        f.write(text)
    return Path(path)


def remove_stale_temporaries(
    directory: str | os.PathLike[str], name: str | None = None
) -> list[Path]:
    """Delete temporary files left by writers that were killed mid-write.

    Only call this when no other process writes to `directory`. With `name`, only
    the temporaries of that final file name (a glob pattern such as
    ``"fluid_*.vtu"`` is allowed) are removed. Returns the removed paths.
    """
    pattern = f".{name if name is not None else '*'}{TEMP_MARKER}*"
    removed = []
    for tmp in sorted(Path(directory).glob(pattern)):
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
            removed.append(tmp)
    return removed
