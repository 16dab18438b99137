"""``bmdp-mc validate FILE [--pairs P] [--paths K] [--seed S] [--json]``: check an abstraction against
Euler-Maruyama simulation of the continuous system.

Exit status 0, or 1 when the share of simulated frequencies inside their intervals is below
``--min-share`` or (when given) the largest prediction gap exceeds ``--max-gap``.
"""

from __future__ import annotations

import argparse
import json

from ..abstraction import load
from ..abstraction.validate import START_MODES, validate
from .argtypes import fraction, nonnegative_float, nonnegative_int, positive_float, positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``validate`` sub-command."""
    p = subparsers.add_parser(
        "validate",
        help="Monte Carlo check of an abstraction's intervals and exit predictions",
        description="Simulate the SDE under the local controllers, with the abstraction's switching rule, "
        "from entry points and interior points of random (triangle, action) pairs, and compare the successor "
        "frequencies with the intervals and the chain's prediction.",
    )
    p.add_argument("file", metavar="FILE", help="abstraction file (from bmdp-mc abstract)")
    p.add_argument("--pairs", type=positive_int, default=100, metavar="P", help="random (triangle, action) pairs (default 100)")
    p.add_argument("--paths", type=positive_int, default=2000, metavar="K", help="simulated paths per pair (default 2000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--dt", type=positive_float, default=1e-3, help="Euler-Maruyama time step (default 0.001)")
    p.add_argument("--start", choices=START_MODES, default="both",
                   help="start points: one entry point and one interior point per pair (default), or only one kind")
    p.add_argument("--min-share", type=fraction, default=0.99, help="required share inside the intervals (default 0.99)")
    p.add_argument("--max-gap", type=nonnegative_float, default=None,
                   help="allowed largest gap between the chain's prediction and the simulation (default: not checked)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Validate; 1 when a goal is missed, else 0."""
    report = validate(load(args.file), pairs=args.pairs, paths=args.paths, seed=args.seed, dt=args.dt, start=args.start)
    ok = report.share_inside >= args.min_share and (args.max_gap is None or report.max_gap <= args.max_gap)
    if args.json:
        print(json.dumps({"file": str(args.file), "ok": ok, **report.to_dict()}))
    else:
        print(report.summary())
        gap = "" if args.max_gap is None else f", max gap <= {args.max_gap:g}"
        print("goals met" if ok else f"goals MISSED (share >= {args.min_share:g}{gap})")
    return 0 if ok else 1
