"""Atomic output files: write to a temporary file in the target's folder, then rename it into place.

An interrupted or failed write leaves the previous file at the target path intact and no partial file
behind; a reader never sees a half-written output. Every command that writes a file goes through
:func:`atomic_path` (or the ``write_*`` shortcuts; :func:`write_files` writes all the temporary files
of a multi-file output, such as PRISM's ``.tra``/``.lab``/``.sta``, before renaming the first;
:func:`atomic_output` streams into an open file), and refuses an output path that names one of its
inputs (:func:`refuse_same_path`, :func:`refuse_overwrite`) before doing any work.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import BinaryIO

from .errors import BmdpError, UsageError

__all__ = [
    "atomic_path", "write_bytes_atomic", "write_text_atomic", "refuse_same_path", "same_file", "check_output",
    "write_file", "write_files", "atomic_output", "refuse_overwrite", "OutputError",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path in ``path``'s folder; on success it is renamed to ``path``, on failure removed.

    The temporary name keeps ``path``'s suffix (so writers that pick a format from it still work) and
    starts with a dot. The renamed file gets the usual permissions (0666 minus the umask), not the
    0600 of a fresh temporary file. A missing target folder raises :class:`FileNotFoundError`.
    """
    target = Path(path)
    folder = target.parent
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=folder)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (UTF-8 unless told otherwise)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether ``a`` and ``b`` name the same file (following symbolic links; hard links count)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve(strict=False) == Path(b).resolve(strict=False)


def refuse_same_path(output: str | os.PathLike[str] | None, *inputs: str | os.PathLike[str] | None) -> None:
    """Raise :class:`~bmdp_mc.errors.UsageError` if ``output`` names the same file as any of ``inputs``.

    ``None`` entries (an option not given) are skipped, so callers can pass optional paths directly.
    """
    if output is None:
        return
    for inp in inputs:
        if inp is not None and same_file(output, inp):
            raise UsageError(f"output {output} is the input file {inp}; choose another output path")


def check_output(output: str | os.PathLike[str] | None, *inputs: str | os.PathLike[str] | None) -> None:
    """Before any work: refuse an ``output`` that is one of ``inputs`` (:func:`refuse_same_path`), a
    folder, or inside a folder that does not exist or cannot be written (:class:`UsageError`)."""
    if output is None:
        return
    refuse_same_path(output, *inputs)
    target = Path(output)
    if target.is_dir():
        raise UsageError(f"output {output} is a folder; give a file path")
    folder = target.parent
    if not folder.is_dir():
        raise UsageError(f"output {output}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"output {output}: folder {folder} is not writable")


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


@contextlib.contextmanager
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


def refuse_overwrite(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike]) -> None:
    """Raise :class:`OutputError` when an output path names one of the input files."""
    inputs = [Path(p) for p in inputs]
    for out in outputs:
        for source in inputs:
            if same_file(out, source):
                raise OutputError(f"output {out} is the input file {source}; choose another output path")
