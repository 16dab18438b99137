"""``bmdp-mc workspace warehouse --size N [--seed S] [--picks K] -o W.json``: generate a workspace (a
warehouse of any size in the bundled map's pattern, :mod:`bmdp_mc.warehouse`)."""

from __future__ import annotations

import argparse

from .argtypes import nonnegative_int, positive_int

__all__ = ["register", "run_warehouse"]


def register(subparsers) -> None:
    """Add the ``workspace`` sub-command and its generators."""
    p = subparsers.add_parser("workspace", help="generate a workspace (warehouse maps of any size)",
                              description="Generate a workspace JSON file.")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", parser_class=type(p))
    kinds.required = True
    w = kinds.add_parser(
        "warehouse", help="aisles of shelves, pick regions p1..pK and a processing station p<K+1>",
        description="A size x size warehouse in the pattern of the bundled models/warehouse.json: shelves 2 x 5 m in "
        "aisles 3 m wide, pick regions p1..pK (1 x 1 m, against shelves, placed by the seed), the processing station "
        "p<K+1> (2 x 2 m) in the corridor along the right wall, the start at (1, 1). With the default 8 picks the "
        "main job's tasks phiG and phiS apply (bmdp-mc run --workspace W.json).")
    w.add_argument("--size", type=positive_int, required=True, metavar="N", help="side of the square floor in metres (11 to 1000)")
    w.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="seed of the placement of the regions (default 0)")
    w.add_argument("--picks", type=positive_int, default=8, metavar="K", help="pick regions (default 8)")
    w.add_argument("-o", "--output", metavar="W.json", required=True, help="workspace file to write")
    w.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="on an error, show the full traceback instead of one line")
    w.set_defaults(run=run_warehouse, prog=w.prog)


def run_warehouse(args: argparse.Namespace) -> int:
    """Generate, validate, write atomically, print one line."""
    from ..atomic import check_output, write_text_atomic
    from ..warehouse import format_workspace, warehouse
    from ..workspace import parse_workspace

    check_output(args.output)
    data = warehouse(args.size, args.seed, picks=args.picks)
    ws = parse_workspace(data, source=data["name"])
    write_text_atomic(args.output, format_workspace(data))
    print(f"{args.output}: {ws.name}, {args.size} x {args.size} m, {len(data['obstacles'])} shelves, "
          f"{args.picks} pick regions and the station p{args.picks + 1}, target {data['triangles']} triangles")
    return 0
