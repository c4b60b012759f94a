"""Run small-matrix numerics with a single BLAS thread.

The engines multiply many small (6×6 to ~100×100) matrices. Multi-threaded
BLAS gains nothing there and, on a loaded machine, loses up to 40× to thread
hand-offs (measured: a 96×96 matmul took 13 ms with 2 OpenBLAS threads under
load, 0.3 ms with one). Parallelism comes from batches of processes instead.
"""

from __future__ import annotations

import functools
import threading

from threadpoolctl import threadpool_limits

__all__ = ["single_blas_thread"]


_depth = threading.local()


def single_blas_thread(func):
    """Decorator: call ``func`` with BLAS limited to one thread.

    Inside another such call the limit already holds and is not set again
    (setting it looks the BLAS libraries up, about 2 ms a call).
    """

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        if getattr(_depth, "value", 0):
            return func(*args, **kwargs)
        _depth.value = 1
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                return func(*args, **kwargs)
        finally:
            _depth.value = 0

    return wrapper
