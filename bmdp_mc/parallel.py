"""Ordered parallel map over worker processes that stops cleanly on Ctrl-C or an error.

Workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group): only the main process sees
the :class:`KeyboardInterrupt`, terminates the workers and re-raises, so the command returns at once
with no worker tracebacks and no process left asleep. SIGINT is blocked while the workers start, so
none of them can be interrupted before it has learnt to ignore it; a Ctrl-C in that moment is
delivered to the main process right after. A worker that dies (e.g. killed for lack of memory) is a
:class:`~bmdp_mc.errors.ResourceError`. With a Dask ``client`` the tasks run on its cluster instead
(:func:`bmdp_mc.cluster.dask_map`).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from .errors import ResourceError

__all__ = ["parallel_map", "ignore_sigint", "sigint_blocked", "sigint_shielded", "stop_pool"]

T = TypeVar("T")


def ignore_sigint() -> None:
    """Worker initializer: ignore SIGINT, then unblock it (see :func:`sigint_blocked`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread while workers start (they inherit the mask, even through exec); a
    Ctrl-C meanwhile is delivered when the block ends."""
    main = threading.current_thread() is threading.main_thread()
    if main:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if main:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def sigint_shielded() -> Iterator[None]:
    """Ignore SIGINT in the block (in the main thread; elsewhere nothing to do), so that a second
    Ctrl-C cannot interrupt the clean-up after the first."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (Python 3.14 has a public method for it)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate()
    else:
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            with contextlib.suppress(Exception):
                process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


def parallel_map(fn: Callable[[Any], T], tasks: Sequence[Any], *, jobs: int,
                 report: Callable[[int, int], None] | None = None, client: Any = None) -> list[T]:
    """``[fn(t) for t in tasks]`` in up to ``jobs`` processes (in this process when ``jobs`` is 1 or
    there is one task); ``report(done, total)`` after each result, in task order. With ``client`` (a
    ``distributed.Client``) the tasks run on its Dask cluster and ``jobs`` is not used."""
    if client is not None:
        from .cluster import dask_map

        return dask_map(client, fn, tasks, report=report)
    total = len(tasks)
    if jobs <= 1 or total <= 1:
        out = []
        for task in tasks:
            out.append(fn(task))
            if report:
                report(len(out), total)
        return out
    pool = ProcessPoolExecutor(max_workers=min(jobs, total), initializer=ignore_sigint)
    try:
        with sigint_blocked():
            futures = [pool.submit(fn, task) for task in tasks]
        out = []
        for future in futures:
            out.append(future.result())
            if report:
                report(len(out), total)
    except BrokenProcessPool:
        stop_pool(pool)
        raise ResourceError(
            "a worker process died (killed by the system, most often for lack of memory); "
            "use fewer processes (--jobs) or a smaller problem"
        ) from None
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)
    return out


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel the pool's pending work and terminate its workers now, shielded from a second Ctrl-C."""
    with sigint_shielded():
        _stop(pool)
