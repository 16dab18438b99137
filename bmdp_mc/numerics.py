"""Bitwise-reproducible numerics: the abstraction's solves run with BLAS on one thread.

OpenBLAS splits some operations (e.g. SuperLU's triangular solves with many right-hand sides) over
as many threads as the machine has cores, and the rounding then depends on the thread count: the
same batch of triangles gave intervals differing in the 17th digit on 1 and on 2 threads. Every
computation of a build therefore runs inside :func:`one_blas_thread`, in a worker process, a Dask
worker or this process alike, so the file is bitwise the same on any machine, for any ``jobs`` and
any scheduler. (Dask's worker processes start with one BLAS thread anyway; a build uses processes,
not threads, for its parallelism.)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

__all__ = ["one_blas_thread", "blas_threads"]

_CONTROLLER: list[Any] = []


def _controller() -> Any:
    """The process's threadpoolctl controller, made once the BLAS libraries of numpy and scipy are loaded."""
    if not _CONTROLLER:
        import numpy  # noqa: F401  (load numpy's and scipy's BLAS before looking for them)
        import scipy.linalg  # noqa: F401
        import scipy.sparse.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS library on one thread (restored afterwards)."""
    with _controller().limit(limits=1, user_api="blas"):
        yield


def blas_threads() -> list[int]:
    """The thread count of each loaded BLAS library (for tests and diagnostics)."""
    return [int(info["num_threads"]) for info in _controller().info() if info["user_api"] == "blas"]
