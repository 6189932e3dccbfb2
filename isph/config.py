"""Process-wide settings: how many threads numba kernels may use.

On a small machine shared with other work, waking a second thread for every
parallel loop can cost milliseconds per loop when the other core is busy, far
more than the loop's work for a few thousand particles.  So parallel numba
loops run on one thread below ``PARALLEL_THRESHOLD`` items and on all threads
above it (the threshold and the timings behind it: ``docs/benchmarks.md``).

BLAS is held to one thread in solver loops (:func:`one_blas_thread`): a
multithreaded OpenBLAS synchronises its threads on every vector operation, which
on a shared 2-core machine made short dot products and scipy's Krylov loops
many times slower (``docs/benchmarks.md``).  threadpoolctl's
``threadpool_limits`` rescans the loaded libraries on every call, so one
controller is built on first use and reused.
"""

from __future__ import annotations

import contextlib
import functools

import numba
import numpy as np
from threadpoolctl import ThreadpoolController

__all__ = ["PARALLEL_THRESHOLD", "balanced_cuts", "max_threads", "one_blas_thread", "threads_for"]

PARALLEL_THRESHOLD = 200_000
_MAX_THREADS = numba.config.NUMBA_NUM_THREADS


def threads_for(n: int) -> int:
    """Set the numba thread count for a loop over `n` items; returns it."""
    k = 1 if n < PARALLEL_THRESHOLD else _MAX_THREADS
    if numba.get_num_threads() != k:
        numba.set_num_threads(k)
    return k


def max_threads() -> int:
    """The threads a parallel numba loop runs on above the threshold."""
    return _MAX_THREADS


def balanced_cuts(work_ptr: np.ndarray, chunks: int) -> np.ndarray:
    """Row bounds (chunks + 1,) splitting the rows into `chunks` runs of about equal
    work, `work_ptr` the cumulative work per row (a CSR indptr or a sum of them)."""
    total = work_ptr[-1]
    cuts = np.searchsorted(work_ptr, total * np.arange(chunks + 1) / chunks, side="left")
    cuts[0], cuts[-1] = 0, work_ptr.size - 1
    return np.maximum.accumulate(cuts).astype(np.int64)


@functools.cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread() -> contextlib.AbstractContextManager:
    """Context manager limiting BLAS (and OpenMP) pools to one thread."""
    return _controller().limit(limits=1)
