"""Process-wide settings: how many threads numba kernels may use.

On a small machine shared with other work, waking a second thread for every
parallel loop costs milliseconds (measured here: 2-3 ms per empty parallel
region on 2 loaded cores, against 1 us on one thread), far more than a
time step of a few thousand particles needs.  So parallel numba loops run on
one thread below ``PARALLEL_THRESHOLD`` items and on all threads above it.

BLAS is held to one thread in solver loops (:func:`one_blas_thread`): on this
2-core machine OpenBLAS with 2 threads made a dot product of 40,000 doubles 80
times slower.  threadpoolctl's ``threadpool_limits`` rescans the loaded
libraries on every call (about 1 ms, twice per time step), so one controller
is built on first use and reused.
"""

from __future__ import annotations

import contextlib
import functools

import numba
from threadpoolctl import ThreadpoolController

__all__ = ["PARALLEL_THRESHOLD", "one_blas_thread", "threads_for"]

PARALLEL_THRESHOLD = 200_000
_MAX_THREADS = numba.config.NUMBA_NUM_THREADS


def threads_for(n: int) -> int:
    """Set the numba thread count for a loop over `n` items; returns it."""
    k = 1 if n < PARALLEL_THRESHOLD else _MAX_THREADS
    if numba.get_num_threads() != k:
        numba.set_num_threads(k)
    return k


@functools.cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread() -> contextlib.AbstractContextManager:
    """Context manager limiting BLAS (and OpenMP) pools to one thread."""
    return _controller().limit(limits=1)
