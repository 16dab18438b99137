"""``bmdp-mc show WORKSPACE [-o map.png] [--triangles N]``: validate a map, triangulate it, summarise and plot."""

from __future__ import annotations

import argparse

import numpy as np

from ..triangulation import DEFAULT_MIN_ANGLE, triangulate
from ..workspace import load_workspace
from ..atomic import check_output
from .argtypes import interval, positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``show`` sub-command."""
    p = subparsers.add_parser(
        "show", help="validate and plot a workspace with its triangulation", description=__doc__.splitlines()[0]
    )
    p.add_argument("workspace", metavar="WORKSPACE", help="workspace JSON file")
    p.add_argument("-o", "--output", metavar="IMAGE",
                   help="write the map with its triangulation to this image (format from the suffix: png, svg, "
                        "pdf, ...; none: .png is added)")
    p.add_argument("--triangles", type=positive_int, metavar="N", help="target triangle count (default: the map's)")
    p.add_argument("--min-angle", type=interval(0.0, 34.0, unit="degrees"), default=DEFAULT_MIN_ANGLE, metavar="DEG",
                   help=f"minimum triangle angle in degrees (default {DEFAULT_MIN_ANGLE:g})")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print a summary of the workspace and its triangulation; write the plot if asked."""
    if args.output:
        from ..plotting import image_path

        check_output(args.output, args.workspace)
        check_output(image_path(args.output), args.workspace)  # an unwritable format fails before any work
    ws = load_workspace(args.workspace)
    tri = triangulate(ws, triangles=args.triangles, min_angle=args.min_angle)
    x0, y0, x1, y1 = ws.bounds.bounds
    counts = np.bincount(tri.region + 1, minlength=len(ws.regions) + 1)
    print(f"workspace  {ws.name}  (digest {ws.digest()[:16]})")
    print(f"bounds     [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}], free area {ws.free.area:g}")
    print(f"obstacles  {len(ws.obstacles)}")
    print(f"start      ({ws.start[0]:g}, {ws.start[1]:g})")
    print(f"robot      sigma {ws.robot.sigma:g}, umax {ws.robot.umax:g}")
    print(f"triangles  {tri.num_triangles} (min angle {args.min_angle:g} deg, largest area {tri.areas.max():.4g})")
    for i, name in enumerate(ws.region_names):
        print(f"region     {name}: area {ws.regions[name].area:g}, {counts[i + 1]} triangles")
    if args.output:
        from ..plotting import plot_workspace, save_figure

        print(f"wrote      {save_figure(plot_workspace(ws, tri), args.output)}")
    return 0
