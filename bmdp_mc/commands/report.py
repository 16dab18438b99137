"""``bmdp-mc report OUT``: rewrite ``OUT/report.html`` from the results and figures of an output folder
of ``bmdp-mc run``."""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``report`` sub-command."""
    p = subparsers.add_parser("report", help="rewrite OUT/report.html from a run's output folder",
                              description=__doc__.splitlines()[0])
    p.add_argument("out", metavar="OUT", help="output folder of `bmdp-mc run` (with results.json)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Write the report and print its path."""
    from ..report import write_report

    print(f"wrote {write_report(args.out)}")
    return 0
