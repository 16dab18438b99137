"""``bmdp-mc simulate ABSTRACTION POLICY [--runs N] [--seed S] [--policy pessimistic|optimistic] [--max-time T] [--json]``:
closed-loop Euler-Maruyama runs of the continuous robot under a policy file."""

from __future__ import annotations

import argparse
import json

from ..simulation import MAX_TIME
from .argtypes import nonnegative_int, positive_float, positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``simulate`` sub-command."""
    p = subparsers.add_parser("simulate", help="simulate the continuous robot under a policy file",
                              description=__doc__.splitlines()[0])
    p.add_argument("abstraction", metavar="ABSTRACTION", help="abstraction file the policy was planned on")
    p.add_argument("policy", metavar="POLICY", help="policy file written by `bmdp-mc plan -o`")
    p.add_argument("--runs", type=positive_int, default=1000, metavar="N", help="number of runs (default 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--policy", dest="which", choices=("pessimistic", "optimistic"), default="pessimistic",
                   help="which policy of the file to execute (default pessimistic)")
    p.add_argument("--max-time", type=positive_float, default=MAX_TIME, metavar="T",
                   help=f"time cap in seconds of robot time; runs still going count as timeouts (default {MAX_TIME:g})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and print the success rate with its Wilson interval and the failures by kind."""
    from ..abstraction import load
    from ..planning import load_policy
    from ..simulation import simulate

    abstraction = load(args.abstraction)
    policy = load_policy(args.policy, abstraction)
    summary = simulate(abstraction, policy, which=args.which, runs=args.runs, seed=args.seed,
                       max_time=args.max_time).summary()
    summary = {"spec": policy.spec, "policy": args.which, **summary, "value_range": policy.value_range(args.which)}
    if args.json:
        print(json.dumps(summary))
        return 0
    lo, hi = summary["ci95"]
    failures = ", ".join(f"{k} {v}" for k, v in summary["failures"].items())
    mean = summary["mean_time"]
    print(f"spec         {policy.spec}  ({args.which} policy)")
    print(f"success      {summary['successes']}/{summary['runs']} = {summary['success_rate']:.4f}  "
          f"(95% Wilson [{lo:.4f}, {hi:.4f}])")
    print(f"failures     {failures}")
    print(f"mean time    {'-' if mean is None else f'{mean:.2f} s'} (successful runs; dt {summary['dt']:g} s, "
          f"cap {summary['max_time']:g} s)")
    vr = summary["value_range"]
    print(f"value range  [{vr['lower']:.6g}, {vr['upper']:.6g}] at the start")
    return 0
