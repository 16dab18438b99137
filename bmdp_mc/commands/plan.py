"""``bmdp-mc plan ABSTRACTION --spec FORMULA [--start X,Y] [-o POLICY] [--json] [--max-memory SIZE]``:
pessimistic and optimistic policies of a co-safe LTL task on an abstraction file, with their value ranges
at the start."""

from __future__ import annotations

import argparse
import json
import math
import sys

from .abstract import add_max_memory
from .argtypes import point

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``plan`` sub-command."""
    p = subparsers.add_parser("plan", help="compute pessimistic and optimistic policies for a co-safe LTL task",
                              description=__doc__.splitlines()[0])
    p.add_argument("abstraction", metavar="ABSTRACTION", help="abstraction file (.npz, from the abstraction build)")
    p.add_argument("--spec", required=True, metavar="FORMULA", help="co-safe LTL formula over the region names")
    p.add_argument("--start", type=point, metavar="X,Y", help="start point (default: the workspace's)")
    p.add_argument("-o", "--output", metavar="POLICY", help="write the policy file (.npz) for `bmdp-mc simulate`")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_max_memory(p, "a plan")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Plan, print the value ranges and timings, write the policy file if asked."""
    from ..abstraction import load
    from ..atomic import atomic_path, check_output
    from ..ltl import precedence_warning
    from ..planning import plan
    from .budget import default_max_memory

    check_output(args.output, args.abstraction)
    result = plan(load(args.abstraction), args.spec, start=args.start,
                  max_memory=args.max_memory or default_max_memory())
    # after planning, so that bad input stays one line on stderr; the spec keeps bmdp_mc's reading
    reading = precedence_warning(args.spec)
    if reading is not None:
        print(f"bmdp-mc plan: {reading}", file=sys.stderr)
    if args.output:
        with atomic_path(args.output) as tmp:
            result.save(tmp)
    if args.json:
        print(json.dumps({"abstraction": str(args.abstraction), **result.to_json(),
                          "policy_file": args.output}))
        return 0
    s = result.seconds
    print(f"spec         {result.spec}")
    print(f"start        ({result.start[0]:g}, {result.start[1]:g}), triangle {result.start_triangle}")
    print(f"product      {result.product.num_states} states ({result.dfa.num_states} DFA states)")
    for name in ("pessimistic", "optimistic"):
        r = getattr(result, name)
        print(f"{name:<12} [{r['lower']:.6g}, {r['upper']:.6g}]  (this policy, nature minimising / maximising)")
    widths = ", ".join(f"{name} [{_width(e['lower'])}, {_width(e['upper'])}]" for name, e in result.errors.items())
    print(f"error        {widths}  (certified widths at the start; -: a sound lower bound, width not certified)")
    b = result.bounded
    print(f"bounded      pessimistic lower within {b['steps']} abstract steps: {b['lower']:.6g}")
    print(f"seconds      dfa {s['dfa']:.4f}, product {s['product']:.4f}, solve {s['solve']:.4f}, "
          f"evaluate {s['evaluate']:.4f}, total {s['total']:.4f}")
    if args.output:
        print(f"wrote        {args.output}")
    for warning in result.warnings:
        print(f"bmdp-mc plan: warning: {warning}", file=sys.stderr)
    return 0


def _width(error: float) -> str:
    """A certified width for the terminal, ``-`` when there is none."""
    return "-" if math.isinf(error) else f"{error:.1e}"
