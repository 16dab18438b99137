"""``bmdp-mc refine FILE --spec FORMULA [--until-gap G] [--budget SECONDS] [--simulate N] -o FILE2``:
split the entry segments whose intervals cost the range at the start most, round by round, and write
the refined abstraction (an ordinary abstraction file).

Each round prints one row (``--json``: one object ``{"rounds": [...]}`` at the end): states,
transitions, seconds, the pessimistic policy's lower bound and the optimistic policy's upper bound at
the start and their gap; with ``--simulate N`` also the simulated success of the round's pessimistic
policy and its 95 % Wilson interval.
"""

from __future__ import annotations

import argparse
import json
import sys

from ..abstraction.refinement import PER_ROUND
from .argtypes import nonnegative_float, nonnegative_int, positive_int

__all__ = ["register", "run"]

_HEADER = f"{'round':>5} {'states':>8} {'trans.':>9} {'splits':>6} {'s':>7} {'total s':>8} {'lower':>8} {'upper':>8} {'gap':>8}"


def register(subparsers) -> None:
    """Add the ``refine`` sub-command."""
    p = subparsers.add_parser("refine", help="refine an abstraction where its intervals cost a task's range most",
                              description="Split, round by round, the entry segments whose intervals cost a task's "
                              "range at the start most, and write the refined abstraction (an ordinary "
                              "abstraction file). One row per round: states, transitions, seconds, the "
                              "pessimistic policy's lower and the optimistic policy's upper bound at the start.")
    p.add_argument("file", metavar="FILE", help="abstraction file (from bmdp-mc abstract or refine)")
    p.add_argument("--spec", required=True, metavar="FORMULA", help="co-safe LTL formula over the region names")
    p.add_argument("-o", "--output", required=True, metavar="FILE2", help="refined abstraction file to write")
    p.add_argument("--until-gap", type=nonnegative_float, metavar="G",
                   help="stop once upper - lower at the start is at most G (default: not checked)")
    p.add_argument("--budget", type=nonnegative_float, metavar="SECONDS",
                   help="start no round after this many seconds of refinement (default: no limit)")
    p.add_argument("--per-round", type=positive_int, default=None, metavar="K",
                   help=f"states refined per round (default {PER_ROUND})")
    p.add_argument("--simulate", type=positive_int, metavar="N",
                   help="simulate each round's pessimistic policy N times (success and Wilson interval)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="simulation seed (default 0)")
    p.add_argument("--jobs", type=positive_int, metavar="J", help="processes for the recomputation (default: all cores)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Refine round by round, print the rows, write the last abstraction."""
    from ..abstraction import load
    from ..abstraction.refinement import refine_rounds
    from ..atomic import check_output
    from ..simulation import simulate

    check_output(args.output, args.file)
    source = load(args.file)
    rows, last = [], source
    rounds = refine_rounds(source, args.spec, until_gap=args.until_gap, budget=args.budget,
                           per_round=args.per_round or PER_ROUND, jobs=args.jobs)
    for last, plan, row in rounds:
        record = row.to_json()
        if args.simulate is not None:
            outcome = simulate(last, plan, runs=args.simulate, seed=args.seed).summary()
            record.update(success=outcome["success_rate"], ci95=outcome["ci95"])
        rows.append(record)
        if not args.json:
            if row.round == 0:  # after round 0 planned: bad input stays one line on stderr
                print(_HEADER + ("" if args.simulate is None else f" {'success':>8} {'95% Wilson':>17}"))
            print(_row(record), flush=True)
    last.save(args.output)  # atomically
    if args.json:
        print(json.dumps({"file": str(args.file), "output": str(args.output), "spec": args.spec, "rounds": rows}))
    else:
        print(f"wrote {args.output}: {last.summary()}", file=sys.stderr)
    return 0


def _row(r: dict) -> str:
    text = (f"{r['round']:>5} {r['states']:>8} {r['transitions']:>9} {r['splits']:>6} {r['seconds']:>7.2f} "
            f"{r['total_seconds']:>8.2f} {r['lower']:>8.4f} {r['upper']:>8.4f} {r['gap']:>8.4f}")
    if "success" in r:
        text += f" {r['success']:>8.4f} [{r['ci95'][0]:.4f}, {r['ci95'][1]:.4f}]"
    return text
