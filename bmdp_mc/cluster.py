"""Running a build's fixed batches as Dask tasks (dask.distributed, the optional ``cluster`` extra).

:func:`connect` opens a client to a running scheduler (``tcp://HOST:PORT``), waits for a worker and
checks that every worker runs the same bmdp_mc source and numeric libraries as this machine (the
results are bitwise those of the process pool only then). :func:`dask_map` is the Dask counterpart
of :func:`~bmdp_mc.parallel.parallel_map`: ordered results, ``report(done, total)`` as tasks finish,
at most a few tasks per worker thread in flight (so neither the graph sent to the scheduler nor the
results waiting on the workers grow with the map), the remaining tasks cancelled on Ctrl-C or an
error. Every problem with the cluster is a :class:`~bmdp_mc.errors.ClusterError` (one line).
"""

from __future__ import annotations

import contextlib
import hashlib
import platform
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError
from pathlib import Path
from typing import Any, TypeVar

from .errors import ClusterError, ResourceError
from .parallel import sigint_shielded

__all__ = ["connect", "scheduler_client", "dask_map", "environment", "check_workers", "INSTALL_HINT",
           "CONNECT_SECONDS", "WORKER_SECONDS", "IN_FLIGHT"]

T = TypeVar("T")

#: How to install what ``--scheduler`` needs.
INSTALL_HINT = "pip install 'bmdp_mc[cluster]' (or: pip install 'dask[distributed]')"
#: Seconds to wait for the scheduler to answer.
CONNECT_SECONDS = 10.0
#: Seconds to wait for the first worker to join the scheduler.
WORKER_SECONDS = 60.0
#: Tasks in flight per worker thread.
IN_FLIGHT = 2
#: Packages whose versions must agree between this machine and every worker.
PACKAGES = ("numpy", "scipy", "shapely", "triangle")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise ClusterError(f"a Dask scheduler needs dask.distributed, which is not installed: {INSTALL_HINT}") from None
    return distributed


def environment() -> dict[str, str]:
    """What the results depend on, on this process: Python, the numeric packages' versions and a
    SHA-256 digest of bmdp_mc's own source files."""
    from importlib.metadata import PackageNotFoundError, version

    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    out = {"python": platform.python_version(), "bmdp_mc source": digest.hexdigest()[:16]}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "missing"
    return out


def check_workers(client: Any) -> None:
    """Raise :class:`ClusterError` naming the first worker whose :func:`environment` differs from this
    process's (or that cannot run bmdp_mc at all)."""
    here = environment()
    found = client.run(environment, on_error="return")
    for worker, theirs in sorted(found.items()):
        if isinstance(theirs, BaseException):
            why = " ".join(str(theirs).split())
            raise ClusterError(f"Dask worker {worker} cannot run bmdp_mc ({type(theirs).__name__}: {why}); "
                               "install the same bmdp_mc on every worker")
        differ = [f"{k} {theirs.get(k)} there, {v} here" for k, v in here.items() if theirs.get(k) != v]
        if differ:
            raise ClusterError(f"Dask worker {worker} differs from this machine ({'; '.join(differ)}); "
                               "install the same versions everywhere, the results depend on them")


def connect(address: str, *, timeout: float | None = None, wait: float | None = None) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` with at least one worker, all of them
    checked by :func:`check_workers`; ``timeout`` seconds for the scheduler to answer (default
    :data:`CONNECT_SECONDS`) and ``wait`` for a worker (default :data:`WORKER_SECONDS`)."""
    distributed = _distributed()
    timeout = CONNECT_SECONDS if timeout is None else timeout
    wait = WORKER_SECONDS if wait is None else wait
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address} ({' '.join(str(exc).split())})") from None
    try:
        try:
            client.wait_for_workers(1, timeout=wait)
        except (TimeoutError, distributed.TimeoutError):
            raise ClusterError(f"no Dask worker joined the scheduler at {address} within {wait:g} s; "
                               f"start one with: dask worker {address}") from None
        check_workers(client)
    except BaseException:
        with sigint_shielded():
            client.close()
        raise
    return client


@contextlib.contextmanager
def scheduler_client(address: str | None) -> Iterator[Any]:
    """:func:`connect` to ``address`` for the block and close the client after it; None without an address."""
    if address is None:
        yield None
        return
    client = connect(address)
    try:
        yield client
    finally:
        with sigint_shielded():
            client.close()


def _threads(client: Any) -> int:
    return max(1, sum(client.nthreads().values()))


def dask_map(client: Any, fn: Callable[[Any], T], tasks: Sequence[Any], *,
             report: Callable[[int, int], None] | None = None) -> list[T]:
    """``[fn(t) for t in tasks]`` as Dask tasks of ``client``'s cluster; ``report(done, total)`` after
    each result (in the order they finish). A task's own exception is raised as it is; a task whose
    workers kept dying is a :class:`ResourceError`, a task the cluster cancelled a :class:`ClusterError`."""
    distributed = _distributed()
    from distributed.scheduler import KilledWorker

    total = len(tasks)
    out: list[Any] = [None] * total
    running: dict[Any, int] = {}
    submitted = done = 0

    def refill() -> list[Any]:
        nonlocal submitted
        limit = IN_FLIGHT * _threads(client)
        new = []
        while submitted < total and len(running) < limit:
            future = client.submit(fn, tasks[submitted], pure=False)
            running[future] = submitted
            new.append(future)
            submitted += 1
        return new

    try:
        queue = distributed.as_completed(refill(), loop=client.loop)
        while done < total:
            future = next(queue)
            index = running.pop(future)
            out[index] = future.result()
            future.release()
            done += 1
            if report:
                report(done, total)
            for future in refill():
                queue.add(future)
    except KilledWorker:
        _cancel(client, running)
        raise ResourceError(
            "Dask workers died running a task (killed by the system, most often for lack of memory); "
            "give the workers more memory or use a smaller problem"
        ) from None
    except CancelledError as exc:  # by the cluster: e.g. the scheduler went away
        _cancel(client, running)
        raise ClusterError(f"the Dask cluster cancelled a task ({' '.join(str(exc).split())}); "
                           "is its scheduler still running?") from None
    except BaseException:
        _cancel(client, running)
        raise
    return out


def _cancel(client: Any, running: dict[Any, int]) -> None:
    """Cancel the tasks still in flight, shielded from a second Ctrl-C."""
    with sigint_shielded(), contextlib.suppress(Exception):
        client.cancel(list(running), force=True)
