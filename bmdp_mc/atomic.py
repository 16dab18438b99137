"""Atomic file output: every file is written to a temporary file in its own folder, then renamed into place.

A reader never sees a half-written file, and a failed write (full disk, interrupted run) leaves the old
file, if any, untouched. :func:`write_files` writes all the temporary files of a multi-file output
(PRISM's ``.tra``/``.lab``/``.sta``) before renaming the first, so a failure while writing changes none
of them. :func:`refuse_overwrite` refuses an output path that is one of the inputs.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Iterable, Iterator, Mapping

from .errors import BmdpError

__all__ = ["write_file", "write_files", "atomic_output", "same_file", "refuse_overwrite", "OutputError"]


class OutputError(BmdpError, ValueError):
    """An output would overwrite an input (the message names both)."""


def write_file(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` atomically; returns the path."""
    return write_files({Path(path): data})[0]


def write_files(contents: Mapping[Path, str | bytes]) -> list[Path]:
    """Write each ``path -> data`` atomically (text as UTF-8): all temporary files first, then the renames.

    A new file gets the permissions ``open()`` would give it; a replaced file keeps its own.
    """
    staged: list[tuple[str, Path]] = []
    try:
        for path, data in contents.items():
            path = Path(path)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            staged.append((tmp, path))
            with os.fdopen(fd, "wb") as out:
                out.write(data.encode("utf-8") if isinstance(data, str) else data)
            os.chmod(tmp, _mode_for(path))
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return [Path(p) for p in contents]


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s contents to; renamed into place when the block ends without error,
    removed otherwise (for writers that stream, such as :mod:`tarfile`)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as out:
            yield out
        os.chmod(tmp, _mode_for(path))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _mode_for(path: Path) -> int:
    try:
        return os.stat(path).st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True when ``a`` and ``b`` name the same file (through links too), existing or not."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def refuse_overwrite(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike]) -> None:
    """Raise :class:`OutputError` when an output path names one of the input files."""
    inputs = [Path(p) for p in inputs]
    for out in outputs:
        for source in inputs:
            if same_file(out, source):
                raise OutputError(f"output {out} is the input {source}; choose another output path")
