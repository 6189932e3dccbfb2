"""The published reference tables the scenes are compared with, shipped as package data.

The CSV files live in ``isph/apps/scenes/reference/`` (their sources in its
``README.md``) and are installed with the package, so a validation works after
a plain ``pip install``.
"""

from __future__ import annotations

from collections.abc import Sequence
from importlib.resources import as_file, files

import numpy as np

__all__ = ["REFERENCE", "read_table"]

#: the folder of the reference tables (a Traversable inside the installed package)
REFERENCE = files(__package__) / "reference"


def read_table(name: str, usecols: Sequence[int] | None = None) -> np.ndarray | None:
    """A reference table (CSV with one header line) as an array, or None if it is absent.

    Parameters
    ----------
    name : str
        File name inside :data:`REFERENCE`, e.g. ``"ghia_re100.csv"``.
    usecols : sequence of int, optional
        The columns to read (default all).

    Returns
    -------
    ndarray or None
        The table's rows, None if the package has no such file.
    """
    source = REFERENCE / name
    if not source.is_file():
        return None
    with as_file(source) as path:
        return np.loadtxt(path, delimiter=",", skiprows=1, usecols=usecols)
