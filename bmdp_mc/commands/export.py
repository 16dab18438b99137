"""``bmdp-mc export SOURCE --format F -o PATH [--spec FORMULA] [--epsilon E] [--const N=V,...]``: write a
model for other tools.

SOURCE is an abstraction file (recognised by its content, whatever its name: its BMDP with region labels,
``failure`` and ``unresolved``) or any model file ``check`` reads (``--const`` defines a PRISM-language
model's undefined constants, as for ``check``). With ``--spec`` the product with the formula's DFA is
exported (label ``accept``). Names the format cannot hold are written under legal ones (one warning line;
the mapping is in the output). An output path that names an input file is refused; every file is
written atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Mapping

from ..atomic import check_output, refuse_overwrite
from ..errors import BmdpError
from ..imdp import IMDP
from ..io import FORMATS, ExportError, export, output_files
from ..io.explicit import explicit_paths
from .argtypes import interval
from .check import parse_constants

__all__ = ["register", "run", "load_source"]


def register(subparsers) -> None:
    """Add the ``export`` sub-command."""
    p = subparsers.add_parser(
        "export",
        help="write an interval MDP as PRISM, PRISM explicit, DRN, UMB or bmdp-tool file",
        description="Write an abstraction's interval MDP (or, with --spec, its product with a co-safe LTL "
        "formula's DFA), or any model file check reads, in another tool's format. Bounds are written "
        "exactly as computed; only --epsilon raises zero lower bounds (and says so in the output).",
    )
    p.add_argument("source", metavar="SOURCE",
                   help="abstraction file (any name) or model file (.prism, .drn, .umb, .tra, .bmdp)")
    p.add_argument("--format", "-f", required=True, choices=FORMATS, help="output format")
    p.add_argument("-o", "--output", required=True, metavar="PATH",
                   help="output file (explicit: the .tra path or its stem; .lab and .sta go beside it)")
    p.add_argument("--spec", metavar="FORMULA", help="co-safe LTL formula: export the product (label 'accept')")
    p.add_argument("--epsilon", type=interval(0.0, 1.0, open_low=True), metavar="E",
                   help="raise every zero lower bound (with upper > 0) to E and drop [0,0] transitions; changes the values")
    p.add_argument("--terminal-label", metavar="LABEL",
                   help="bmdp-tool: label of the terminal states (default: accept, else goal)")
    p.add_argument("--pad-actions", action="store_true",
                   help="bmdp-tool: give every state the same number of actions (IntervalMDP.jl needs it)")
    p.add_argument("--const", metavar="N=V,...", default="",
                   help="values of a PRISM-language model's undefined constants, e.g. K=2,p=0.1 (as for check)")
    p.set_defaults(run=run)


def load_source(source: str | Path, spec: str | None = None, constants: Mapping[str, object] | None = None) -> IMDP:
    """The interval MDP of an abstraction or model file, or its product with ``spec``'s DFA.

    ``constants`` define the undefined constants of a PRISM-language model; a name the model does not
    declare, or one it defines itself (PRISM refuses to redefine those too), is an :class:`ExportError`.
    """
    from ..abstraction import FORMAT as ABSTRACTION_FORMAT
    from ..npzfile import archive_format

    source = Path(source)
    found = archive_format(source)
    if found is not None and found.startswith(ABSTRACTION_FORMAT.split("/")[0] + "/"):
        if constants:
            raise ExportError(f"{source}: --const applies to PRISM-language models, not to abstraction files")
        from ..abstraction import load

        model = load(source).imdp  # another version of the format: load names it
    elif found is not None:
        raise BmdpError(f"{source}: a {found.split('/')[0].removeprefix('bmdp_mc-')} file, not an abstraction "
                        "or model file")
    else:
        model = _load_model(source, constants or {})
    if spec is not None:
        from ..product import product_for_formula

        model = product_for_formula(model, spec).imdp
        # Storm's built-in labels of the source describe its states, not the product's: the formats
        # derive ``init`` from the product's initial state instead
        model = model.replace(labels={k: v for k, v in model.labels.items() if k not in ("init", "deadlock")})
    return model


def _load_model(source: Path, constants: Mapping[str, object]) -> IMDP:
    from ..checking import READERS, load_model
    from ..io.stormpy_models import import_stormpy, read_prism

    if constants and READERS.get(source.suffix.lower()) is not read_prism:
        raise ExportError(f"{source}: --const applies to PRISM-language models (.prism, .nm, .pm) only")
    if constants and source.exists():
        try:
            program = import_stormpy().parse_prism_program(str(source))
        except Exception:  # a syntax error: load_model reports it
            return load_model(source, constants)
        defined = {c.name: c.defined for c in program.constants}
        for name in constants:
            if name not in defined:
                raise ExportError(f"{source}: constant {name!r} given with --const is not a constant of the model")
            if defined[name]:
                raise ExportError(f"{source}: constant {name!r} is defined in the model; --const sets only "
                                  f"undefined constants (as in PRISM)")
    return load_model(source, constants)


def run(args: argparse.Namespace) -> int:
    """Export SOURCE; prints one line per file written."""
    inputs = explicit_paths(args.source) if Path(args.source).suffix == ".tra" else [args.source]
    refuse_overwrite(output_files(args.output, args.format), inputs)
    check_output(args.output)
    model = load_source(args.source, args.spec, parse_constants(args.const))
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
