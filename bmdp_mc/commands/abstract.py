"""``bmdp-mc abstract WORKSPACE -o FILE [--density D] [--triangles N] [--margin M] [--jobs J]``: build and
save the BMDP abstraction of a workspace."""

from __future__ import annotations

import argparse
import sys

from ..abstraction import build
from ..abstraction.build import DEFAULT_DENSITY, DEFAULT_DIRECTIONS
from ..abstraction.boundary import MARGIN
from ..abstraction.chain import DIRECTION_COUNTS
from ..atomic import check_output
from .argtypes import nonnegative_float, positive_float, positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``abstract`` sub-command."""
    p = subparsers.add_parser(
        "abstract",
        help="build the BMDP abstraction of a workspace and save it",
        description="Triangulate a workspace, compute a local controller per triangle edge on a locally "
        "consistent Markov chain, and save the interval MDP with the controllers to one file.",
    )
    p.add_argument("workspace", metavar="WORKSPACE", help="workspace JSON file")
    p.add_argument("-o", "--output", metavar="FILE", required=True, help="abstraction file to write (.npz)")
    p.add_argument("--density", type=positive_float, default=DEFAULT_DENSITY, metavar="D",
                   help=f"chain nodes per unit area (default {DEFAULT_DENSITY:g})")
    p.add_argument("--triangles", type=positive_int, default=None, metavar="N",
                   help="target number of triangles (default: the workspace's, else 826)")
    p.add_argument("--directions", type=int, choices=DIRECTION_COUNTS, default=DEFAULT_DIRECTIONS,
                   help=f"full-speed control directions (default {DEFAULT_DIRECTIONS})")
    p.add_argument("--margin", type=nonnegative_float, default=MARGIN, metavar="M",
                   help="the intervals bound the exit probabilities of start points at least M lattice spacings "
                   f"from the triangle's edges; smaller M: wider intervals (default {MARGIN:g})")
    p.add_argument("--jobs", type=positive_int, default=None, metavar="J", help="worker processes (default: all cores)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Build, save, print the one-line summary."""
    check_output(args.output, args.workspace)
    abstraction = build(
        args.workspace,
        density=args.density,
        triangles=args.triangles,
        directions=args.directions,
        margin=args.margin,
        jobs=args.jobs,
        progress=sys.stderr.isatty(),
    )
    abstraction.save(args.output)
    print(f"{args.output}: {abstraction.summary()}")
    return 0
