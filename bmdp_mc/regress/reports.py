"""The reports of a manifest run: a text table (:func:`format_results`), JSON (:func:`results_json`) and
JUnit XML (:func:`junit_xml`)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

from .judging import DISAGREE, DRIFT, ERROR, PASS, UPDATED
from .manifest import Manifest
from .running import Run

__all__ = ["format_results", "results_json", "junit_xml"]


def _num(value: float | None, spec: str = ".9g") -> str:
    return "-" if value is None else format(value, spec)


def format_results(run: Run) -> str:
    """The results as a text table (case, lower, upper, expected, diff, time, status) with failure notes."""
    header = ("case", "lower", "upper", "expected", "diff", "time", "status")
    rows = []
    for r in run.results:
        expected = "-" if r.expected_lower is None and r.expected_upper is None else (
            f"[{_num(r.expected_lower)}, {_num(r.expected_upper)}]"
        )
        status = r.status if r.status in (PASS, UPDATED) else r.status.upper()
        rows.append((r.name, _num(r.lower), _num(r.upper), expected, _num(r.diff, ".1e"), f"{r.seconds:.2f}s", status))
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in (header, *rows)]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for ws, build, seconds in run.builds:
        opts = ", ".join(f"{k}={v}" for k, v in build)
        lines.append(f"abstraction of {ws}{f' ({opts})' if opts else ''} built in {seconds:.2f}s")
    for r in run.results:
        if r.message:
            lines.append(f"{r.name}: {r.status}: {r.message}")
    n, failed = len(run.results), run.failed
    lines.append(f"{n} case{'s' if n != 1 else ''}: {n - failed} passed, {failed} failed")
    return "\n".join(lines)


def results_json(manifest: Manifest, run: Run) -> dict[str, Any]:
    """A JSON-ready summary of a run: the manifest, counts and the per-case results."""
    return {
        "manifest": str(manifest.path),
        "cases": [r.to_json() for r in run.results],
        "passed": len(run.results) - run.failed,
        "failed": run.failed,
        "abstractions": [
            {"workspace": ws, **dict(build), "seconds": seconds} for ws, build, seconds in run.builds
        ],
    }


def junit_xml(manifest: Manifest, run: Run) -> str:
    """JUnit XML of a run: one testsuite (the manifest), one testcase per case.

    Drifts and disagreements are ``failure`` elements, checking errors ``error`` elements.
    """
    failures = sum(r.status in (DRIFT, DISAGREE) for r in run.results)
    errors = sum(r.status == ERROR for r in run.results)
    total = sum(r.seconds for r in run.results)
    counts = {"tests": str(len(run.results)), "failures": str(failures), "errors": str(errors), "time": f"{total:.3f}"}
    root = ET.Element("testsuites", {"name": "bmdp-mc regress", **counts})
    suite = ET.SubElement(root, "testsuite", {"name": manifest.name, "skipped": "0", **counts})
    cases = {c.name: c for c in manifest.cases}
    for r in run.results:
        tc = ET.SubElement(suite, "testcase", {"name": r.name, "classname": f"regress.{manifest.name}", "time": f"{r.seconds:.3f}"})
        if r.failed:
            tag = "error" if r.status == ERROR else "failure"
            ET.SubElement(tc, tag, {"message": r.message, "type": r.status}).text = r.message
        case = cases[r.name]
        consts = ",".join(f"{k}={str(v).lower() if isinstance(v, bool) else v!r}" for k, v in r.constants)
        ET.SubElement(tc, "system-out").text = (
            f"{case.source}\n{case.checked_property}\n" + (f"constants: {consts}\n" if consts else "")
            + f"engines: {', '.join(r.engines)}\n"
            f"lower = {r.lower!r}\nupper = {r.upper!r}"
            + (f"\nstorm: [{r.storm_lower!r}, {r.storm_upper!r}] ({r.comparison})" if r.storm_lower is not None else "")
        )
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
