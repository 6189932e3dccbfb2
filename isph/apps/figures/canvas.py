"""The one way isph makes a figure: a matplotlib ``Figure`` on an Agg canvas, no pyplot.

pyplot keeps a global list of open figures and a global backend; a library
that calls it changes its caller's state (and leaks figures unless each one is
closed).  A ``Figure`` with its own ``FigureCanvasAgg`` is an ordinary object:
it renders without a display, is freed when dropped, and leaves matplotlib's
global backend alone.  Every plot of isph (case figures, particle renders,
animations, study plots) is built by :func:`new_figure` or :func:`subplots`
and written by :func:`save_png`.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["figure_image", "new_figure", "save_image", "save_png", "subplots"]


def new_figure(size: tuple[float, float], dpi: int = 100) -> Any:
    """An empty figure of `size` inches (width, height) on its own Agg canvas.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def subplots(
    nrows: int = 1, ncols: int = 1, *, size: tuple[float, float], dpi: int = 100, **options: Any
) -> tuple[Any, Any]:
    """A figure and its grid of axes (``Figure.subplots``; `options` go to it).

    Returns
    -------
    (matplotlib.figure.Figure, Axes or ndarray of Axes)
    """
    fig = new_figure(size, dpi)
    return fig, fig.subplots(nrows, ncols, **options)


def figure_image(fig: Any) -> np.ndarray:
    """The figure rendered by its canvas: (height, width, 3) uint8 RGB."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def save_png(
    fig: Any,
    path: str | os.PathLike[str],
    *,
    dpi: float | None = None,
    colours: int | None = None,
    tight: bool = False,
) -> Path:
    """Write `fig` as a PNG, atomically (the folder is created).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or os.PathLike
    dpi : float, optional
        Resolution (default: the figure's).
    colours : int, optional
        Quantise to a palette of this many colours (line plots need no more
        than 256: a third of the file size).
    tight : bool
        Apply ``tight_layout`` first.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    from ...io import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if tight:
        fig.tight_layout()
    with atomic_write(path) as tmp:
        if colours is None:
            fig.savefig(tmp, format="png", dpi=dpi or fig.dpi)
        else:
            from PIL import Image

            buffer = io.BytesIO()
            fig.savefig(buffer, format="png", dpi=dpi or fig.dpi)
            buffer.seek(0)
            with Image.open(buffer) as image:
                image.convert("RGB").quantize(colors=colours).save(tmp, format="PNG", optimize=True)
    return path


def save_image(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write an (height, width, 3) uint8 image as a PNG, atomically (the folder is created)."""
    from PIL import Image

    from ...io import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        Image.fromarray(np.asarray(image, dtype=np.uint8)).save(tmp, format="PNG")
    return path
