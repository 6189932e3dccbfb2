"""One particle frame as a VTK unstructured grid (``.vtu``) that ParaView opens.

Each particle is a point and a ``VTK_VERTEX`` cell (so ParaView draws it with the
default "Surface" representation, no Glyph filter needed). The file is written by
meshio in binary, zlib-compressed XML with 64-bit block headers, atomically
(:mod:`isph.io.atomic`).

VTK points always have three coordinates, and ParaView treats an array as a vector
only when it has three components, so 1D/2D points are padded with zeros and so are
the (n, d) vector fields; :func:`read_frame` with ``dim=d`` strips the padding again.
Integer arrays (particle kind, free-surface flag) keep their integer type; booleans
are stored as ``uint8`` 0/1 (VTK XML has no boolean type).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import meshio
import numpy as np

from ..arguments import as_points
from ..errors import InputError
from .atomic import atomic_write

__all__ = ["VTU_DTYPES", "read_frame", "write_frame"]

#: Array types the VTU format stores exactly (meshio's ``numpy_to_vtu_type``).
VTU_DTYPES = tuple(
    np.dtype(t)
    for t in (
        np.float32, np.float64, np.int8, np.int16, np.int32, np.int64,
        np.uint8, np.uint16, np.uint32, np.uint64,
    )
)  # fmt: skip

# meshio writes array names straight into XML attributes without escaping.
_FORBIDDEN_NAME_CHARS = set('<>&"') | {chr(c) for c in range(32)}


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not name:
        raise InputError(f"point_data keys must be non-empty strings; got {name!r}")
    bad = sorted(set(name) & _FORBIDDEN_NAME_CHARS)
    if bad:
        raise InputError(
            f"point_data name {name!r} contains characters not allowed in a VTU array name: {bad!r}"
        )
    return name


def _pad_columns(a: np.ndarray, width: int = 3) -> np.ndarray:
    """Return `a` (n, k) with zero columns appended up to `width` (same dtype)."""
    out = np.zeros((a.shape[0], width), dtype=a.dtype)
    out[:, : a.shape[1]] = a
    return out


def _as_point_array(name: str, values: object, n: int, d: int) -> np.ndarray:
    """Validate one point-data field: (n,) scalar or (n, d) vector, VTU dtype."""
    a = np.asarray(values)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    if a.dtype not in VTU_DTYPES:
        raise InputError(
            f"point_data[{name!r}] has dtype {a.dtype}; VTU stores only "
            f"{', '.join(str(t) for t in VTU_DTYPES)} (or bool, stored as uint8)"
        )
    if a.shape == (n,):
        return np.ascontiguousarray(a)
    if a.shape == (n, d):
        return _pad_columns(a) if d < 3 else np.ascontiguousarray(a)
    raise InputError(
        f"point_data[{name!r}] must have shape ({n},) (scalar) or ({n}, {d}) (vector, "
        f"one component per coordinate); got {a.shape}"
    )


def write_frame(
    path: str | os.PathLike[str],
    points: object,
    point_data: Mapping[str, object] | None = None,
) -> Path:
    """Write particle positions and per-particle fields to a ``.vtu`` file.

    Parameters
    ----------
    path : str or os.PathLike
        Destination, ending in ``.vtu``; its directory must exist. Replaced
        atomically if it exists.
    points : array_like, shape (n,) or (n, d), d in {1, 2, 3}
        Particle positions (finite). Stored as float64 with z (and y) = 0 padding.
    point_data : mapping of str to array_like, optional
        Per-particle fields: shape (n,) for scalars, (n, d) for vectors (padded to
        3 components). Kept in their dtype (float32/64, (u)int8..64; bool as uint8).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    path = Path(path)
    if path.suffix != ".vtu":
        raise InputError(
            f"path must end in '.vtu' (ParaView picks the reader by suffix); got {path}"
        )
    x = as_points(points)
    n, d = x.shape
    if point_data is not None and not isinstance(point_data, Mapping):
        raise InputError(
            f"point_data must be a mapping name -> array; got {type(point_data).__name__}"
        )
    data = {
        _check_name(name): _as_point_array(name, values, n, d)
        for name, values in (point_data or {}).items()
    }
    mesh = meshio.Mesh(
        _pad_columns(x) if d < 3 else x,
        [("vertex", np.arange(n, dtype=np.int64).reshape(n, 1))],
        point_data=data,
    )
    with atomic_write(path) as tmp:
        meshio.vtu.write(tmp, mesh, binary=True, compression="zlib", header_type="UInt64")
    return path


def read_frame(
    path: str | os.PathLike[str], dim: int | None = None
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a frame written by :func:`write_frame`.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.vtu`` file.
    dim : {1, 2, 3}, optional
        Spatial dimension of the run. If given, the zero padding added on writing is
        removed from the points and from every 3-component array (an error is raised
        if a padded column is not zero). By default everything is returned as stored
        (points (n, 3)).

    Returns
    -------
    points : ndarray, shape (n, 3) or (n, dim)
    point_data : dict of str to ndarray
    """
    if dim not in (None, 1, 2, 3):
        raise InputError(f"dim must be 1, 2, 3 or None; got {dim!r}")
    path = Path(path)
    if not path.is_file():
        raise InputError(f"path {path} is not an existing file")
    mesh = meshio.read(path, file_format="vtu")
    points = np.asarray(mesh.points)
    point_data = {name: np.asarray(a) for name, a in mesh.point_data.items()}
    if dim is None or dim == 3:
        return points, point_data
    points = _strip_padding(points, dim, "points")
    for name, a in point_data.items():
        if a.ndim == 2 and a.shape[1] == 3:
            point_data[name] = _strip_padding(a, dim, f"point_data[{name!r}]")
    return points, point_data


def _strip_padding(a: np.ndarray, dim: int, what: str) -> np.ndarray:
    if np.any(a[:, dim:] != 0):
        raise InputError(
            f"{what} has non-zero components beyond dim={dim}; the frame is not {dim}D"
        )
    return np.ascontiguousarray(a[:, :dim])
