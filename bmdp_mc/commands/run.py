"""``bmdp-mc run [--workspace JSON] [--runs N] [--out DIR] [--json] [--density D] [--jobs J] [--format png|svg]``
(also ``--seed``, ``--triangles``, ``--with-smr``, ``--with-imdp``):
the main job: abstraction (cached), phiG and phiS, plans, simulations, table, JSON, figures and report.

The stages are logged on stderr as they finish (one line each, with its time; a progress line on a
terminal for the long ones); stdout has the table and, last, where everything was written, or with
``--json`` one line of JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..abstraction.build import DEFAULT_DENSITY
from ..baselines import BASELINES
from .abstract import add_max_memory
from .argtypes import nonnegative_int, positive_float, positive_int

__all__ = ["register", "run"]



def register(subparsers) -> None:
    """Add the ``run`` sub-command."""
    from ..plotting import FIGURE_FORMATS

    p = subparsers.add_parser(
        "run", help="the main job: warehouse, phiG and phiS, table, figures and report",
        description="The main job: the abstraction (cached in OUT/cache), the tasks phiG and phiS, both policies, "
        "simulated runs of the pessimistic policy, a table on stdout (stage lines with their times on stderr), "
        "the figures, results.json and OUT/report.html.")
    p.add_argument("--workspace", metavar="JSON",
                   help="map (default: the warehouse bundled with the package, models/warehouse.json)")
    p.add_argument("--runs", type=positive_int, default=1000, metavar="N", help="simulated runs per spec (default 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="random seed of the simulations (default 0)")
    p.add_argument("--out", default="out", metavar="DIR", help="output directory (default out/)")
    p.add_argument("--density", type=positive_float, default=DEFAULT_DENSITY, metavar="D",
                   help=f"chain nodes per unit area of the abstraction (default {DEFAULT_DENSITY:g})")
    p.add_argument("--triangles", type=positive_int, metavar="N", help="target triangle count (default: the map's)")
    p.add_argument("--jobs", type=positive_int, metavar="J", help="processes for the abstraction (default: all cores)")
    for name in BASELINES:
        p.add_argument(f"--with-{name}", action="store_true", help=f"add the {name.upper()} baseline's rows")
    p.add_argument("--imdp-seconds", type=positive_float, default=60.0, metavar="T",
                   help="wall-clock budget of each iMDP run, per spec (default 60)")
    p.add_argument("--format", dest="figure_format", choices=FIGURE_FORMATS, default="png",
                   help="image format of the figures (default png)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON object (one line)")
    add_max_memory(p, "a build or a plan")
    p.set_defaults(run=run)


def _command(args: argparse.Namespace, workspace: str) -> list[str]:
    """The command line that reproduces this run, every option spelled out."""
    cmd = ["bmdp-mc", "run", "--workspace", workspace, "--runs", str(args.runs), "--seed", str(args.seed),
           "--out", str(args.out), "--density", f"{args.density:g}", "--format", args.figure_format]
    for flag, value in (("--triangles", args.triangles), ("--jobs", args.jobs)):
        if value is not None:
            cmd += [flag, str(value)]
    cmd += [f"--with-{name}" for name in BASELINES if getattr(args, f"with_{name}")]
    if args.with_imdp:
        cmd += ["--imdp-seconds", f"{args.imdp_seconds:g}"]
    return cmd + (["--json"] if args.json else [])


def _check_before_work(args: argparse.Namespace, workspace: str) -> None:
    """Refuse, before any work, a map that lacks the specs' regions or a build over the memory budget."""
    from pathlib import Path

    from ..errors import WorkspaceError
    from ..ltl import parse
    from ..experiment import SPECS, cache_path
    from ..workspace import load_workspace
    from .budget import check_build, check_plans, default_max_memory, estimate_build

    ws = load_workspace(workspace)
    for name, spec in SPECS.items():
        missing = sorted(set(parse(spec).propositions) - set(ws.region_names))
        if missing:
            raise WorkspaceError(f"{workspace}: {name} needs the regions {', '.join(missing)}, which the map "
                                 f"does not have (its regions: {', '.join(ws.region_names) or 'none'})")
    if not cache_path(ws, Path(args.out) / "cache", density=args.density, triangles=args.triangles).exists():
        estimate = estimate_build(ws, args.density, args.triangles, args.jobs)
        budget = args.max_memory or default_max_memory()
        check_build(estimate, budget)
        check_plans(estimate, SPECS, tuple(ws.region_names), budget)


def run(args: argparse.Namespace) -> int:
    """Run the main job and print its table (or JSON) and where it wrote its files."""
    from ..experiment import DEFAULT_WORKSPACE, format_summary, run_main_job
    from .budget import default_max_memory

    workspace = args.workspace if args.workspace is not None else str(DEFAULT_WORKSPACE)
    _check_before_work(args, workspace)
    methods = ("bmdp", *(name for name in BASELINES if getattr(args, f"with_{name}")))
    rows = run_main_job(workspace, out=args.out, runs=args.runs, seed=args.seed, density=args.density,
                        triangles=args.triangles, jobs=args.jobs, methods=methods,
                        options={"imdp_seconds": args.imdp_seconds}, figure_format=args.figure_format,
                        max_memory=args.max_memory or default_max_memory(),
                        command=_command(args, workspace), log=lambda s: print(s, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps({"rows": [r.to_json() for r in rows]}))
        return 0
    figures = sum(len(r.extra.get("figures", {})) for r in rows)
    print(format_summary(rows))
    print()
    print(f"wrote {Path(args.out) / 'report.html'} (open it in a browser): the table, {figures} figures, "
          f"table.md, results.json and the policy files, in {args.out}")
    return 0
