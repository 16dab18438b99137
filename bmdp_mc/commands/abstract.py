"""``bmdp-mc abstract WORKSPACE -o FILE [--density D] [--triangles N] [--jobs J | --scheduler ADDRESS]
[--max-memory SIZE]``: build and save the BMDP abstraction of a workspace, in local processes or as
tasks of a Dask cluster (docs/large-worlds.md)."""

from __future__ import annotations

import argparse
import sys

from ..abstraction import build
from ..abstraction.build import DEFAULT_DENSITY, DEFAULT_DIRECTIONS
from ..abstraction.chain import DIRECTION_COUNTS
from ..atomic import check_output
from ..workspace import load_workspace
from .argtypes import byte_size, format_bytes, positive_float, positive_int, scheduler_address
from .budget import MEMORY_SHARE, check_build, default_max_memory, estimate_build

__all__ = ["register", "run", "add_max_memory"]


def register(subparsers) -> None:
    """Add the ``abstract`` sub-command."""
    p = subparsers.add_parser(
        "abstract",
        help="build the BMDP abstraction of a workspace and save it",
        description="Triangulate a workspace, compute a local controller per triangle edge on a locally "
        "consistent Markov chain, and save the interval MDP over entry states (where the robot entered "
        "each triangle) with the controllers to one file.",
    )
    p.add_argument("workspace", metavar="WORKSPACE", help="workspace JSON file")
    p.add_argument("-o", "--output", metavar="FILE", required=True, help="abstraction file to write (.npz)")
    p.add_argument("--density", type=positive_float, default=DEFAULT_DENSITY, metavar="D",
                   help=f"chain nodes per unit area (default {DEFAULT_DENSITY:g})")
    p.add_argument("--triangles", type=positive_int, default=None, metavar="N",
                   help="target number of triangles (default: the workspace's, else 826)")
    p.add_argument("--directions", type=int, choices=DIRECTION_COUNTS, default=DEFAULT_DIRECTIONS,
                   help=f"full-speed control directions (default {DEFAULT_DIRECTIONS})")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--jobs", type=positive_int, default=None, metavar="J",
                       help="worker processes (default: all cores)")
    where.add_argument("--scheduler", type=scheduler_address, default=None, metavar="ADDRESS",
                       help="run the batches of triangles on the Dask cluster of the scheduler at ADDRESS "
                       "(tcp://HOST:PORT; needs the cluster extra, dask[distributed])")
    add_max_memory(p)
    p.set_defaults(run=run)


def add_max_memory(p: argparse.ArgumentParser, work: str = "a build") -> None:
    """The ``--max-memory`` option of the commands that build an abstraction or plan (``work``: what it refuses)."""
    p.add_argument("--max-memory", type=byte_size, default=None, metavar="SIZE",
                   help=f"refuse {work} whose estimated memory exceeds SIZE, e.g. 8G (default: "
                   f"{MEMORY_SHARE * 100:.0f}%% of this machine's memory, {format_bytes(default_max_memory())})")


def run(args: argparse.Namespace) -> int:
    """Build, save, print the one-line summary."""
    from ..cluster import scheduler_client

    check_output(args.output, args.workspace)
    ws = load_workspace(args.workspace)
    # with a scheduler the workers are elsewhere: this machine holds the result (one process's estimate)
    estimate = estimate_build(ws, args.density, args.triangles, 1 if args.scheduler else args.jobs)
    check_build(estimate, args.max_memory or default_max_memory())
    with scheduler_client(args.scheduler) as client:
        abstraction = build(
            ws,
            density=args.density,
            triangles=args.triangles,
            directions=args.directions,
            jobs=args.jobs,
            progress=sys.stderr.isatty(),
            client=client,
        )
    abstraction.save(args.output)
    print(f"{args.output}: {abstraction.summary()}")
    return 0
