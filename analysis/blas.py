"""Run small-matrix numerics with a single BLAS thread.

The engines multiply many small (6×6 to ~100×100) matrices. Multi-threaded
BLAS gains nothing there and, on a loaded machine, loses up to 40× to thread
hand-offs (measured: a 96×96 matmul took 13 ms with 2 OpenBLAS threads under
load, 0.3 ms with one). Parallelism comes from batches of processes instead.
"""

from __future__ import annotations

import functools

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


def single_blas_thread(func):
    """Decorator: call ``func`` with BLAS limited to one thread."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return wrapper
