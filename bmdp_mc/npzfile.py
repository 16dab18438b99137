"""Reading bmdp_mc's own ``.npz`` files (abstractions, policies) safely: never unpickling, and checking
the ``format`` member that names the file kind and its version."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["read_members", "typed_meta", "archive_format"]


def archive_format(path: str | Path) -> str | None:
    """The ``format`` member of one of bmdp_mc's ``.npz`` archives at ``path`` (e.g.
    ``bmdp_mc-abstraction/1``), whatever the file's name; None for any other file (missing, not a zip
    archive, no scalar string ``format`` member)."""
    path = Path(path)
    if not path.is_file() or not zipfile.is_zipfile(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if "format" not in data.files:
                return None
            found = data["format"]
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return None
    return str(found) if found.dtype.kind == "U" and found.shape == () else None


def read_members(path: str | Path, *, fmt: str, kind: str, error: type[Exception]) -> dict[str, np.ndarray]:
    """All members of the archive at ``path``, whose ``format`` member must equal ``fmt``.

    Every problem is an ``error`` whose one-line message names the file and says it is not ``kind``
    (e.g. "an abstraction file"), or which format it has instead.
    """
    path = Path(path)
    if path.is_file() and not zipfile.is_zipfile(path):
        raise error(f"{path}: not {kind} (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as data:
            members = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise error(f"{path}: not {kind} ({exc})") from None
    found = members.get("format")
    if found is None or found.dtype.kind != "U" or found.shape != ():
        raise error(f"{path}: not {kind} (no format member)")
    if str(found) != fmt:
        raise error(f"{path}: format {str(found)!r}, this version reads {fmt!r}")
    return members


def typed_meta(members: dict[str, np.ndarray], dtypes: dict[str, Any]) -> dict[str, Any]:
    """Check that every member named in ``dtypes`` is present with its dtype (``KeyError`` /
    ``TypeError`` naming it otherwise) and return the UTF-8 JSON ``meta`` member, decoded."""
    for name, dtype in dtypes.items():
        if name not in members:
            raise KeyError(f"missing member {name!r}")
        if members[name].dtype != dtype:
            raise TypeError(f"member {name!r} has dtype {members[name].dtype}, expected {np.dtype(dtype)}")
    return json.loads(members["meta"].tobytes().decode("utf-8"))
