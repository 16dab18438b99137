"""``bmdp-mc regress MANIFEST``: run a regression manifest, compare with expected values and Storm."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import regress
from ..atomic import check_output, refuse_overwrite, write_file
from .argtypes import positive_int

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``regress`` sub-command."""
    p = subparsers.add_parser(
        "regress",
        help="run a regression manifest of models and properties",
        description=(
            "Run every case of a TOML manifest; a case fails when a value drifts from its expected value "
            "by more than its tolerance, when native and Storm disagree, or when checking fails. "
            "Exit status: 0 all passed, 1 a case failed, 2 bad manifest or usage."
        ),
    )
    p.add_argument("manifest", metavar="MANIFEST", type=Path, help="the manifest (.toml)")
    p.add_argument("--update", action="store_true", help="write the current values into the manifest where expected values are missing or drifted")
    p.add_argument("--junit", metavar="FILE", type=Path, help="also write JUnit XML to FILE")
    p.add_argument("--json", action="store_true", help="print the per-case results as JSON instead of a table")
    p.add_argument("--jobs", metavar="J", type=positive_int, default=1, help="run cases in J processes (default 1)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the manifest; returns 1 if any case failed, else 0. The manifest (``--update``) and the JUnit
    report are written atomically."""
    check_output(args.junit, args.manifest)
    manifest = regress.load_manifest(args.manifest)
    if args.junit:  # before the run: a report must not overwrite the manifest or a case's file
        refuse_overwrite([args.junit], [args.manifest, *(c.source for c in manifest.cases)])
    outcome = regress.run_manifest(manifest, jobs=args.jobs)
    if args.update:
        text = regress.updated_text(manifest, regress.update_values(outcome))
        if text != manifest.text:
            write_file(args.manifest, text)
        outcome = regress.accept_updates(outcome)
    if args.junit:
        write_file(args.junit, regress.junit_xml(manifest, outcome))
    if args.json:
        print(json.dumps(regress.results_json(manifest, outcome), indent=2))
    else:
        print(regress.format_results(outcome))
    return 1 if outcome.failed else 0
