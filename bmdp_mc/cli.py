"""The ``bmdp-mc`` command line: one sub-command per module in :mod:`bmdp_mc.commands`.

Exit status: 0 success, 1 a cross-check or regression disagreed, 2 bad input or usage (one line on
stderr, no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import BmdpError

__all__ = ["main"]

#: Sub-command modules under bmdp_mc.commands; each defines ``register(subparsers)`` which adds its
#: parser and sets ``run=callable(args) -> int`` as default.
COMMANDS: tuple[str, ...] = (
    "show",
    "check",
    "regress",
    "export",
    "dfa",
    "abstract",
    "validate",
    "plan",
    "simulate",
    "run",
    "report",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # usage errors: one line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered."""
    parser = _Parser(prog="bmdp-mc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"bmdp_mc.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except BmdpError as exc:
        print(f"bmdp-mc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"bmdp-mc {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
