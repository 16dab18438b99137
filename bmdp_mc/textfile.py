"""Reading input files that must be text: one clear error for a missing, unreadable or binary file."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import BmdpError

__all__ = ["read_text"]


def read_text(path: str | os.PathLike[str], *, error: type[BmdpError], kind: str = "a text file") -> str:
    """The UTF-8 text of ``path``; a missing or unreadable file, a folder, a NUL byte or bytes that are
    not UTF-8 raise ``error`` with a one-line message naming the file (and the byte offset)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not {kind}") from None
    except OSError as exc:
        raise error(f"{path}: {exc.strerror or exc}") from None
    if data.startswith(b"PK\x03\x04"):
        raise error(f"{path}: not {kind} (it is a zip archive, e.g. an .npz abstraction or policy file)")
    nul = data.find(b"\0")
    if nul >= 0:
        raise error(f"{path}: not {kind} (binary data: NUL byte at offset {nul})")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not {kind} (byte 0x{data[exc.start]:02x} at offset {exc.start} is not UTF-8 text)") from None
    return text.removeprefix("\ufeff")
