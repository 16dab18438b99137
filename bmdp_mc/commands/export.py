"""``bmdp-mc export SOURCE --format F -o PATH [--spec FORMULA] [--epsilon E]``: write a model for other tools.

SOURCE is an abstraction file (``.npz``: its BMDP with region labels and ``failure``) or any model file
``check`` reads. With ``--spec`` the product with the formula's DFA is exported (label ``accept``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..atomic import check_output
from ..imdp import IMDP
from ..io import FORMATS, export

__all__ = ["register", "run", "load_source"]


def _epsilon(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must lie in (0, 1], got {text}")
    return value


def register(subparsers) -> None:
    """Add the ``export`` sub-command."""
    p = subparsers.add_parser(
        "export",
        help="write an interval MDP as PRISM, PRISM explicit, DRN, UMB or bmdp-tool file",
        description="Write an abstraction's interval MDP (or, with --spec, its product with a co-safe LTL "
        "formula's DFA), or any model file check reads, in another tool's format. Bounds are written "
        "exactly as computed; only --epsilon raises zero lower bounds (and says so in the output).",
    )
    p.add_argument("source", metavar="SOURCE", help="abstraction file (.npz) or model file (.prism, .drn, .umb, ...)")
    p.add_argument("--format", "-f", required=True, choices=FORMATS, help="output format")
    p.add_argument("-o", "--output", required=True, metavar="PATH",
                   help="output file (explicit: the .tra path or its stem; .lab and .sta go beside it)")
    p.add_argument("--spec", metavar="FORMULA", help="co-safe LTL formula: export the product (label 'accept')")
    p.add_argument("--epsilon", type=_epsilon, metavar="E",
                   help="raise every zero lower bound (with upper > 0) to E and drop [0,0] transitions; changes the values")
    p.add_argument("--terminal-label", metavar="LABEL",
                   help="bmdp-tool: label of the terminal states (default: accept, else goal)")
    p.add_argument("--pad-actions", action="store_true",
                   help="bmdp-tool: give every state the same number of actions (IntervalMDP.jl needs it)")
    p.set_defaults(run=run)


def load_source(source: str | Path, spec: str | None = None) -> IMDP:
    """The interval MDP of an abstraction or model file, or its product with ``spec``'s DFA."""
    source = Path(source)
    if source.suffix.lower() == ".npz":
        from ..abstraction import load

        model = load(source).imdp
    else:
        from ..checking import load_model

        model = load_model(source)
    if spec is not None:
        from ..product import product_for_formula

        model = product_for_formula(model, spec).imdp
        # Storm's built-in labels of the source describe its states, not the product's: the formats
        # derive ``init`` from the product's initial state instead
        model = model.replace(labels={k: v for k, v in model.labels.items() if k not in ("init", "deadlock")})
    return model


def run(args: argparse.Namespace) -> int:
    """Export SOURCE; prints one line per file written."""
    check_output(args.output, args.source)
    model = load_source(args.source, args.spec)
    written = export(
        model,
        args.output,
        args.format,
        epsilon=args.epsilon,
        terminal_label=args.terminal_label,
        pad_actions=args.pad_actions,
    )
    print(f"exported {model.num_states} states, {model.num_choices} choices, {model.num_transitions} transitions "
          f"as {args.format}{f' (epsilon {args.epsilon!r})' if args.epsilon is not None else ''}:")
    for path in written:
        print(f"  {path}")
    return 0
