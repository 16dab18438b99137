"""Progress on stderr for long steps run from a terminal: a bar with counts and an ETA when the step
reports its progress (:func:`progress_bar`), else a line with the elapsed time, and a bar with an
ETA when the step's duration can be estimated (:func:`activity`). Nothing is drawn when stderr is not
a terminal, and a step shorter than :data:`DELAY` seconds draws nothing at all."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import Callable, Iterator, TextIO

__all__ = ["progress_bar", "activity", "format_duration", "DELAY"]

#: Steps shorter than this (seconds) show no progress.
DELAY = 2.0
#: Seconds between redraws of an :func:`activity` line.
TICK = 0.5


def format_duration(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _bar(fraction: float, width: int) -> str:
    filled = int(width * min(max(fraction, 0.0), 1.0))
    return f"[{'#' * filled}{'.' * (width - filled)}]"


def progress_bar(label: str, *, width: int = 30, unit: str = "batches",
                 stream: TextIO | None = None) -> Callable[[int, int], None]:
    """A callback ``(done, total)`` that redraws ``label [###...] done/total unit, elapsed, ETA`` on
    stderr (the ETA extrapolates the time per unit so far); the line ends when ``done == total``."""
    started = time.perf_counter()

    def report(done: int, total: int) -> None:
        out = stream or sys.stderr
        elapsed = time.perf_counter() - started
        eta = f", ETA {format_duration(elapsed * (total - done) / done)}" if 0 < done < total else ""
        out.write(f"\r\033[K{label} {_bar(done / total if total else 1.0, width)} {done}/{total} {unit}, "
                  f"{format_duration(elapsed)}{eta}")
        if done >= total:
            out.write("\n")
        out.flush()

    return report


@contextlib.contextmanager
def activity(label: str, *, expected: float | None = None, enabled: bool | None = None, width: int = 30,
             stream: TextIO | None = None) -> Iterator[None]:
    """Show, while the block runs and once it has taken :data:`DELAY` s, ``label`` with the elapsed
    time, and with ``expected`` (an estimate of the block's seconds) a bar and an ETA. ``enabled``
    defaults to "stderr is a terminal". The line is erased when the block ends."""
    out = stream or sys.stderr
    if enabled is None:
        enabled = out.isatty()
    if not enabled:
        yield
        return
    started = time.perf_counter()
    done = threading.Event()
    drawn = False

    def draw() -> None:
        nonlocal drawn
        while not done.wait(TICK):
            elapsed = time.perf_counter() - started
            if elapsed < DELAY:
                continue
            if expected:
                left = expected - elapsed
                eta = f"ETA {format_duration(left)}" if left > 0 else "ETA soon"
                text = f"{label} {_bar(elapsed / expected, width)} {format_duration(elapsed)}, {eta} (estimated)"
            else:
                text = f"{label} ... {format_duration(elapsed)}"
            out.write(f"\r\033[K{text}")
            out.flush()
            drawn = True

    thread = threading.Thread(target=draw, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        if drawn:
            out.write("\r\033[K")
            out.flush()
