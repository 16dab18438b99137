"""The atomic output helper: rename on success, old file intact and no temporary left on failure."""

from __future__ import annotations

import os

import pytest

from bmdp_mc.atomic import atomic_path, refuse_same_path, write_bytes_atomic, write_text_atomic
from bmdp_mc.errors import UsageError


def test_write_replaces_whole_file_with_usual_permissions(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    write_text_atomic(target, "new text")
    assert target.read_text() == "new text"
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask
    write_bytes_atomic(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert os.listdir(tmp_path) == ["out.txt"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_keeps_old_file_and_leaves_no_temporary(tmp_path, exc):
    target = tmp_path / "a.npz"
    target.write_bytes(b"good")
    with pytest.raises(exc):
        with atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp.suffix == ".npz"
            tmp.write_bytes(b"half")
            raise exc
    assert target.read_bytes() == b"good"
    assert os.listdir(tmp_path) == ["a.npz"]


def test_missing_folder_is_an_oserror(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_text_atomic(tmp_path / "no" / "x.txt", "x")


def test_refuse_same_path(tmp_path):
    a = tmp_path / "a.json"
    a.write_text("{}")
    (tmp_path / "link.json").symlink_to(a)
    refuse_same_path(None, a)
    refuse_same_path(tmp_path / "b.json", a, None)
    with pytest.raises(UsageError, match="a.json"):
        refuse_same_path(a, tmp_path / "b.json", a)
    with pytest.raises(UsageError):
        refuse_same_path(tmp_path / "link.json", a)
    with pytest.raises(UsageError):
        refuse_same_path(tmp_path / "." / "a.json", str(a))
