"""Reading bmdp_mc's own ``.npz`` files (abstractions, policies) safely: never unpickling, and checking
the ``format`` member that names the file kind and its version; writing them with the members that
compress deflated and the others stored (:func:`write_archive`)."""

from __future__ import annotations

import json
import math
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

__all__ = ["read_members", "write_archive", "typed_meta", "archive_format", "check_member_sizes", "MemberSizeError",
           "MAX_RATIO", "SAMPLE_BYTES"]

#: The kinds of bmdp_mc's own archives, by the name part of their ``format`` member (before the version).
KINDS = {"bmdp_mc-abstraction": "an abstraction file", "bmdp_mc-policy": "a policy file"}
#: Bytes of a member compressed on trial to decide whether it is stored deflated.
SAMPLE_BYTES = 1 << 20
#: Most bytes deflate can give per compressed byte (its limit is about 1032); a member claiming more
#: is damaged or hostile.
MAX_RATIO = 1100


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


class MemberSizeError(ValueError):
    """A member of an archive claims more data than the archive holds."""


def check_member_sizes(path: str | Path) -> None:
    """Check, before reading any array, that every ``.npy`` member's header (shape x item size) fits in
    the bytes the member really has, and that no member claims more bytes than the archive file holds
    (both stored and compressed members); raises :class:`MemberSizeError` naming the member.

    This keeps a damaged or hostile header (e.g. a shape of 10**12 doubles) from asking for terabytes;
    a compressed member must also not claim more than :data:`MAX_RATIO` bytes per compressed byte.
    """
    size = Path(path).stat().st_size
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            stored = info.compress_type == zipfile.ZIP_STORED
            if info.compress_size > size or (stored and info.file_size != info.compress_size):
                raise MemberSizeError(f"member {info.filename!r} claims {info.file_size} bytes, more than the archive holds")
            if not stored and info.file_size > MAX_RATIO * info.compress_size + 4096:
                raise MemberSizeError(f"member {info.filename!r} claims {info.file_size} bytes from {info.compress_size} "
                                      "compressed bytes, more than deflate can give")
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as f:
                try:
                    version = np.lib.format.read_magic(f)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(f, max_header_size=10_000)
                except (ValueError, SyntaxError, EOFError, OSError) as exc:
                    raise MemberSizeError(f"member {info.filename!r} has a bad array header ({exc})") from None
                header = f.tell()
            claimed = math.prod(shape) * dtype.itemsize
            if claimed > info.file_size - header:
                raise MemberSizeError(
                    f"member {info.filename!r} claims shape {shape} of {dtype} ({claimed} bytes), "
                    f"but holds {info.file_size - header} bytes"
                )


def read_members(path: str | Path, *, fmt: str, kind: str, error: type[Exception]) -> dict[str, np.ndarray]:
    """All members of the archive at ``path``, whose ``format`` member must equal ``fmt``.

    Every problem is an ``error`` whose one-line message names the file and says it is not ``kind``
    (e.g. "an abstraction file"), or which format it has instead.
    """
    path = Path(path)
    if path.is_file() and not zipfile.is_zipfile(path):
        raise error(f"{path}: not {kind} (not an .npz archive)")
    try:
        check_member_sizes(path)
        with np.load(path, allow_pickle=False) as data:
            members = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except MemberSizeError as exc:
        raise error(f"{path}: not {kind} ({exc})") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, MemoryError) as exc:
        raise error(f"{path}: not {kind} ({exc})") from None
    found = members.get("format")
    if found is None or found.dtype.kind != "U" or found.shape != ():
        raise error(f"{path}: not {kind} (no format member)")
    found = str(found)
    if found != fmt:
        other = KINDS.get(found.split("/")[0])
        if other is not None and other != kind:
            raise error(f"{path}: not {kind}: it is {other} (format {found!r}); expected format {fmt!r}")
        raise error(f"{path}: format {found!r}, this version reads {fmt!r}")
    return members


def _write_members(f: BinaryIO, members: Mapping[str, np.ndarray]) -> None:
    """Write ``members`` as an ``.npz`` archive (``np.load`` reads it) to the open binary file ``f``:
    each member deflated when its first :data:`SAMPLE_BYTES` shrink by at least 10 % (level 1 on
    trial), else stored, so incompressible data (such as full-precision floats) is read back at disk
    speed. Members carry a fixed date, so equal contents give equal bytes."""
    with zipfile.ZipFile(f, "w", allowZip64=True) as archive:
        for name, value in members.items():
            array = np.asanyarray(value)
            sample = np.ascontiguousarray(array).reshape(-1)[: max(1, SAMPLE_BYTES // max(array.itemsize, 1))].tobytes()
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            small = len(zlib.compress(sample, 1)) < 0.9 * len(sample)
            info.compress_type = zipfile.ZIP_DEFLATED if small else zipfile.ZIP_STORED
            with archive.open(info, "w", force_zip64=True) as out:
                np.lib.format.write_array(out, array, allow_pickle=False)


def write_archive(f: BinaryIO, *, fmt: str, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
    """Write one of bmdp_mc's archives, as :func:`read_members` and :func:`typed_meta` read it, to the open
    binary file ``f``: the ``format`` member ``fmt``, ``meta`` as a UTF-8 JSON member (keys sorted) and
    ``arrays`` (:func:`_write_members`)."""
    _write_members(f, {
        "format": np.array(fmt),
        "meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8),
        **arrays,
    })


def typed_meta(members: dict[str, np.ndarray], dtypes: dict[str, Any]) -> dict[str, Any]:
    """Check that every member named in ``dtypes`` is present with its dtype (``KeyError`` /
    ``TypeError`` naming it otherwise) and return the UTF-8 JSON ``meta`` member, decoded."""
    for name, dtype in dtypes.items():
        if name not in members:
            raise KeyError(f"missing member {name!r}")
        if members[name].dtype != dtype:
            raise TypeError(f"member {name!r} has dtype {members[name].dtype}, expected {np.dtype(dtype)}")
    return json.loads(members["meta"].tobytes().decode("utf-8"))
