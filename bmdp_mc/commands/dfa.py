"""``bmdp-mc dfa FORMULA [--json | --dot]``: the minimal DFA of good prefixes of a co-safe LTL formula."""

from __future__ import annotations

import argparse
import json
import sys

from ..ltl import parse, precedence_warning, to_dfa
from ..ltl.dfa import DEFAULT_MAX_STATES
from .argtypes import positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``dfa`` sub-command."""
    p = subparsers.add_parser(
        "dfa", help="minimal DFA of a co-safe LTL formula", description=__doc__.splitlines()[0]
    )
    p.add_argument("formula", metavar="FORMULA", help="co-safe LTL formula, e.g. 'F(a & X F b)'")
    form = p.add_mutually_exclusive_group()
    form.add_argument("--json", action="store_true",
                      help="print states, initial, accepting, propositions and transitions as one line of JSON")
    form.add_argument("--dot", action="store_true", help="print the automaton in Graphviz dot syntax")
    p.add_argument("--max-dfa-states", type=positive_int, default=DEFAULT_MAX_STATES, metavar="N",
                   help=f"refuse automata with more than N states (default {DEFAULT_MAX_STATES:,})")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the DFA of ``args.formula`` as a table, JSON or dot."""
    formula = parse(args.formula)
    dfa = to_dfa(formula, max_states=args.max_dfa_states)
    warning = precedence_warning(args.formula)  # after the DFA: bad input stays one line on stderr
    if warning is not None:
        print(f"bmdp-mc dfa: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(dfa.as_dict()))
    elif args.dot:
        print(dfa.to_dot(), end="")
    else:
        sink = dfa.rejecting_sink
        accepting = ", ".join(map(str, sorted(dfa.accepting))) or "none"
        print(f"formula       {formula}")
        print(f"propositions  {' '.join(dfa.propositions) or '(none)'}")
        print(f"states        {dfa.num_states} (initial {dfa.initial}; accepting {accepting}; "
              f"rejecting sink {'none' if sink is None else sink})")
        print()
        print("from    to  guard")
        for state, edges in enumerate(dfa.transitions):
            for guard, target in edges:
                print(f"{state:>4}  {target:>4}  {guard}")
    return 0
