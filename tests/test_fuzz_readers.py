"""Property-based fuzzing of the input readers (workspace JSON, PRISM language, DRN, LTL): on random bytes
and on random mutations of valid files, a reader returns a model or raises a
:class:`~bmdp_mc.errors.BmdpError`; nothing else (no other exception, no crash of the process).

The PRISM and DRN readers hand the text to Storm, whose parser can kill the process; each of those
examples runs in a forked child, and a child killed by a signal fails the test. Example counts are kept
small so the module takes a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import traceback
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bmdp_mc.errors import BmdpError
from conftest import SMALL

ROOT = Path(__file__).resolve().parents[1]
PRISM = (ROOT / "models" / "examples" / "interval_chain.prism").read_text()
DRN = (ROOT / "models" / "examples" / "zero_lower_bound.drn").read_text()
WORKSPACE = json.dumps(SMALL, indent=1)
LTL = "(!p9 U (p1|p3)) & F(p2 & X F(p4 | p5)) & (a R b)"

#: More examples: BMDP_FUZZ_EXAMPLES=2000 (each Storm example runs in a forked child).
SCALE = int(os.environ.get("BMDP_FUZZ_EXAMPLES", "0"))
FUZZ = settings(max_examples=SCALE or 100, deadline=None, derandomize=not SCALE,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
STORM_FUZZ = settings(FUZZ, max_examples=SCALE or 40)


@st.composite
def mutated(draw, text: str) -> bytes:
    """``text`` with a few random edits: deletions, insertions and replacements of characters or of
    bytes, duplicated slices, and special tokens (numbers that are not probabilities, divisions by zero)."""
    data = bytearray(text.encode())
    specials = [b"0/0", b"1/0", b"inf", b"nan", b"-1", b"1e400", b"[", b"]", b"\x00", b"\xff", b"\n", b"init",
                b"state", b"@model", b"{", b"}", b'"', b"9999999999999999999999"]
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["delete", "insert", "replace", "duplicate"]))
        if kind == "delete":
            del data[i:i + draw(st.integers(1, 8))]
        elif kind == "insert":
            data[i:i] = draw(st.one_of(st.sampled_from(specials), st.binary(min_size=1, max_size=4)))
        elif kind == "replace":
            data[i:i + 1] = draw(st.sampled_from(specials))
        else:
            j = draw(st.integers(i, min(len(data), i + 40)))
            data[i:i] = data[i:j]
    return bytes(data)


def _reads_or_refuses(read, path: Path) -> None:
    """``read(path)`` either returns or raises a BmdpError."""
    try:
        read(path)
    except BmdpError as exc:
        assert str(exc), "an error without a message"


def _in_child(read, path: Path) -> None:
    """:func:`_reads_or_refuses` in a forked child; the child's failure or death fails the test."""
    from bmdp_mc.io.stormpy_models import import_stormpy

    import_stormpy()  # once, in the parent: the children inherit it
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(rfd)
        status = 0
        try:
            _reads_or_refuses(read, path)
        except BaseException:
            os.write(wfd, traceback.format_exc().encode()[-4000:])
            status = 1
        os._exit(status)
    os.close(wfd)
    with os.fdopen(rfd, "rb") as f:
        report = f.read().decode(errors="replace")
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = signal.Signals(os.WTERMSIG(status)).name
        pytest.fail(f"the reader killed the process with {sig} on:\n{path.read_bytes()!r}")
    assert os.WEXITSTATUS(status) == 0, f"{report}\non input:\n{path.read_bytes()!r}"


@FUZZ
@given(data=st.one_of(st.binary(max_size=300), mutated(WORKSPACE)))
def test_workspace_reader(tmp_path, data):
    from bmdp_mc.workspace import load_workspace

    path = tmp_path / "w.json"
    path.write_bytes(data)
    _reads_or_refuses(load_workspace, path)


@STORM_FUZZ
@given(data=st.one_of(st.binary(max_size=300), mutated(PRISM)))
def test_prism_reader(tmp_path, data):
    from bmdp_mc.checking import load_model

    path = tmp_path / "m.prism"
    path.write_bytes(data)
    _in_child(load_model, path)


@STORM_FUZZ
@given(data=st.one_of(st.binary(max_size=300), mutated(DRN)))
def test_drn_reader(tmp_path, data):
    from bmdp_mc.checking import load_model

    path = tmp_path / "m.drn"
    path.write_bytes(data)
    _in_child(load_model, path)


@FUZZ
@given(text=st.one_of(st.text(max_size=60), mutated(LTL).map(lambda b: b.decode("utf-8", "replace"))))
def test_ltl_reader(text):
    from bmdp_mc.ltl import parse, to_dfa

    try:
        to_dfa(parse(text), max_states=2000)
    except BmdpError as exc:
        assert str(exc)
