"""``regress --update``: drifted cases accepted (:func:`accept_updates`), the values to write
(:func:`update_values`) and the manifest's text with them rewritten in place (:func:`updated_text`,
checked to parse back to the intended data)."""

from __future__ import annotations

import re
import tomllib
from dataclasses import replace
from typing import Mapping

from .judging import DRIFT, UPDATED
from .manifest import Manifest, ManifestError, within
from .running import Run

__all__ = ["accept_updates", "update_values", "updated_text"]


def accept_updates(run: Run) -> Run:
    """The run as seen by ``--update``: drifted cases become ``updated`` (their values are now expected)."""
    results = tuple(
        replace(r, status=UPDATED, message=f"expected values updated ({r.message})") if r.status == DRIFT else r
        for r in run.results
    )
    return replace(run, results=results)


_CASE_HEADER = re.compile(r"\s*\[\[\s*case\s*\]\]\s*(#.*)?$")
_ANY_HEADER = re.compile(r"\s*\[")
_KEY_LINE = re.compile(r"(?P<head>\s*(?P<key>lower|upper)\s*=\s*)(?P<value>[^#\s]+)(?P<tail>.*)$", re.S)
_ASSIGNMENT = re.compile(r"\s*[A-Za-z0-9_\"'.-]+\s*=")


def _case_blocks(lines: list[str]) -> list[tuple[int, int]]:
    """(start, end) line ranges of the ``[[case]]`` tables, header excluded, outside multi-line strings."""
    blocks, start, in_string = [], None, None
    for i, line in enumerate(lines):
        if in_string is None and _ANY_HEADER.match(line):
            if start is not None:
                blocks.append((start, i))
                start = None
            if _CASE_HEADER.match(line):
                start = i + 1
        for quote in ('"""', "'''"):
            if (in_string in (None, quote)) and line.count(quote) % 2:
                in_string = None if in_string == quote else quote
    if start is not None:
        blocks.append((start, len(lines)))
    return blocks


def _complete(line: str) -> bool:
    """True when ``line`` is a whole key/value pair by itself (not the first line of a multi-line value)."""
    try:
        tomllib.loads(line)
    except tomllib.TOMLDecodeError:
        return False
    return True


def updated_text(manifest: Manifest, values: Mapping[str, Mapping[str, float]]) -> str:
    """The manifest text with the expected values ``values[case name][key]`` (key ``lower``/``upper``) set.

    Only those lines change (or, when missing, are inserted after the case's last key); everything
    else, comments and order included, is kept. The result is re-parsed and compared with the
    intended data; a manifest this cannot rewrite safely raises :class:`ManifestError`.
    """
    lines = manifest.text.splitlines(keepends=True)
    blocks = _case_blocks(lines)
    if len(blocks) != len(manifest.cases):
        raise ManifestError(f"{manifest.path}: --update needs one '[[case]]' header line per case")
    newline = "\r\n" if "\r\n" in manifest.text else "\n"
    inserts: list[tuple[int, str]] = []
    for case, (start, end) in zip(manifest.cases, blocks):
        new = values.get(case.name, {})
        found: dict[str, int] = {}
        last = start - 1
        for i in range(start, end):
            m = _KEY_LINE.match(lines[i])
            if m and m["key"] not in found:
                found[m["key"]] = i
                if m["key"] in new:
                    lines[i] = f"{m['head']}{new[m['key']]!r}{m['tail']}"
            if _ASSIGNMENT.match(lines[i]) and _complete(lines[i]):
                last = i
        for key in ("lower", "upper"):
            if key in new and key not in found:
                at = found["lower"] if key == "upper" and "lower" in found else last
                indent = re.match(r"\s*", lines[at] if at >= start else "")[0]
                inserts.append((at + 1, f"{indent}{key} = {new[key]!r}{newline}"))
                found[key] = at
    for at, _, text in sorted(((at, seq, text) for seq, (at, text) in enumerate(inserts)), reverse=True):
        if at > 0 and not lines[at - 1].endswith(("\n", "\r")):
            lines[at - 1] += newline
        lines.insert(at, text)
    result = "".join(lines)
    _verify_update(manifest, result, values)
    return result


def update_values(run: Run) -> dict[str, dict[str, float]]:
    """What ``--update`` writes: per case, the current value of each expected value that is missing
    or outside its tolerance (values within tolerance, e.g. hand-worked ones, are kept)."""
    out: dict[str, dict[str, float]] = {}
    for r in run.results:
        if r.lower is None or r.upper is None:
            continue
        keys = {
            key: got
            for key, got, want in (("lower", r.lower, r.expected_lower), ("upper", r.upper, r.expected_upper))
            if want is None or not within(got, want, r.tolerance, r.rtol)
        }
        if keys:
            out[r.name] = keys
    return out


def _verify_update(manifest: Manifest, text: str, values: Mapping[str, Mapping[str, float]]) -> None:
    want = {**manifest.raw, "case": [dict(t) for t in manifest.raw["case"]]}
    for table in want["case"]:
        table.update(values.get(table["name"], {}))
    try:
        got = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        got = None
    if got != want:
        raise ManifestError(f"{manifest.path}: --update could not rewrite the expected values safely; edit them by hand")
