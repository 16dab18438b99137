"""``bmdp-mc run [--workspace models/warehouse.json] [--runs N] [--out DIR] [--json] [--density D] [--jobs J]``
(also ``--seed``, ``--triangles``, ``--with-smr``, ``--with-imdp``):
the main job: abstraction (cached), phiG and phiS, plans, simulations, table, JSON and plots."""

from __future__ import annotations

import argparse
import json
import sys

from .abstract import add_max_memory
from .argtypes import nonnegative_int, positive_float, positive_int

__all__ = ["register", "run"]

#: Optional baseline methods: flag name -> module under bmdp_mc.baselines.
BASELINES = ("smr", "imdp")


def register(subparsers) -> None:
    """Add the ``run`` sub-command."""
    from ..mainjob import DEFAULT_WORKSPACE

    p = subparsers.add_parser("run", help="the main job: warehouse, phiG and phiS, table and plots",
                              description=__doc__.splitlines()[0])
    p.add_argument("--workspace", default=DEFAULT_WORKSPACE, metavar="JSON", help=f"map (default {DEFAULT_WORKSPACE})")
    p.add_argument("--runs", type=positive_int, default=1000, metavar="N", help="simulated runs per spec (default 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="random seed of the simulations (default 0)")
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default out/)")
    p.add_argument("--density", type=positive_float, default=750.0, metavar="D",
                   help="chain nodes per unit area of the abstraction (default 750)")
    p.add_argument("--triangles", type=positive_int, metavar="N", help="target triangle count (default: the map's)")
    p.add_argument("--jobs", type=positive_int, metavar="J", help="processes for the abstraction (default: all cores)")
    for name in BASELINES:
        p.add_argument(f"--with-{name}", action="store_true", help=f"add the {name.upper()} baseline's rows")
    p.add_argument("--imdp-seconds", type=positive_float, default=60.0, metavar="T",
                   help="wall-clock budget of each iMDP run, per spec (default 60)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object")
    add_max_memory(p)
    p.set_defaults(run=run)


def _check_before_work(args: argparse.Namespace) -> None:
    """Refuse, before any work, a map that lacks the specs' regions or a build over the memory budget."""
    from pathlib import Path

    from ..errors import WorkspaceError
    from ..ltl import parse
    from ..mainjob import SPECS, cache_path
    from ..workspace import load_workspace
    from .budget import check_build, default_max_memory, estimate_build

    ws = load_workspace(args.workspace)
    for name, spec in SPECS.items():
        missing = sorted(set(parse(spec).propositions) - set(ws.region_names))
        if missing:
            raise WorkspaceError(f"{args.workspace}: {name} needs the regions {', '.join(missing)}, which the map "
                                 f"does not have (its regions: {', '.join(ws.region_names) or 'none'})")
    if not cache_path(ws, Path(args.out) / "cache", density=args.density, triangles=args.triangles).exists():
        check_build(estimate_build(ws, args.density, args.triangles, args.jobs), args.max_memory or default_max_memory())


def run(args: argparse.Namespace) -> int:
    """Run the main job and print its table (or JSON)."""
    from ..mainjob import format_table, run_main_job

    _check_before_work(args)
    methods = ("bmdp", *(name for name in BASELINES if getattr(args, f"with_{name}")))
    rows = run_main_job(args.workspace, out=args.out, runs=args.runs, seed=args.seed, density=args.density,
                        triangles=args.triangles, jobs=args.jobs, methods=methods, options={"imdp_seconds": args.imdp_seconds},
                        log=lambda s: print(s, file=sys.stderr))
    if args.json:
        print(json.dumps({"rows": [r.to_json() for r in rows]}))
    else:
        print(format_table(rows))
        print(f"\nwrote {args.out}/table.md, {args.out}/results.json and the plots")
    return 0
