"""The ``bmdp-mc`` command line: one sub-command per module in :mod:`bmdp_mc.commands`.

Exit status: 0 success, 1 a cross-check or regression disagreed, 2 bad input, file, resource or usage
(one line on stderr naming the file and, where known, the line or field; no traceback), 3 an internal
error (one line; ``--debug`` shows the traceback), 130 interrupted (Ctrl-C: one line ``interrupted``),
141 standard output closed early (e.g. ``bmdp-mc dfa ... | head``: quiet). See docs/errors.md.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import traceback
from collections.abc import Iterator

from .errors import BmdpError, message_lines

__all__ = ["main", "entry", "build_parser", "EXIT_USAGE", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_PIPE"]

#: Exit status of bad input, files, resources or usage.
EXIT_USAGE = 2
#: Exit status of an unexpected error (a bug: please report it with the ``--debug`` traceback).
EXIT_INTERNAL = 3
#: Exit status after Ctrl-C (128 + SIGINT, as a shell reports a process killed by it).
EXIT_INTERRUPTED = 130
#: Exit status when standard output was closed by its reader (128 + SIGPIPE).
EXIT_PIPE = 141

#: Sub-command modules under bmdp_mc.commands; each defines ``register(subparsers)`` which adds its
#: parser and sets ``run=callable(args) -> int`` as default.
COMMANDS: tuple[str, ...] = (
    "workspace",
    "show",
    "check",
    "regress",
    "export",
    "dfa",
    "abstract",
    "validate",
    "refine",
    "plan",
    "simulate",
    "run",
    "report",
)

_DEBUG_HELP = "on an error, show the full traceback instead of one line"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # usage errors: one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered; ``--debug`` is accepted before or after
    the sub-command."""
    parser = _Parser(prog="bmdp-mc", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"bmdp_mc.commands.{name}").register(sub)
    for command in sub.choices.values():
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
    return parser


def _message(exc: BaseException) -> str:
    """The error's message, whitespace collapsed within each line."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    elif isinstance(exc, MemoryError):
        text = "out of memory" + (f" ({exc})" if str(exc) else "")
    else:
        text = str(exc) or type(exc).__name__
    return message_lines(text)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to shield
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _stdout_closed() -> int:
    """Standard output's reader went away: silence the final flush and exit quietly."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return EXIT_PIPE


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    prog = "bmdp-mc"
    try:
        args = build_parser().parse_args(argv)
        debug = args.debug
        prog = getattr(args, "prog", None) or f"bmdp-mc {args.command}"  # a command with kinds names its kind
        status = int(args.run(args) or 0)
        sys.stdout.flush()
        return status
    except KeyboardInterrupt:
        with _sigint_ignored():  # a second Ctrl-C must not interrupt the message
            if debug:
                traceback.print_exc()
            print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError as exc:
        if exc.filename is None:  # our stdout, not a file we write
            return _stdout_closed()
        return _fail(prog, exc, debug, EXIT_USAGE)
    except (BmdpError, OSError, MemoryError) as exc:
        return _fail(prog, exc, debug, EXIT_USAGE)
    except Exception as exc:  # a bug: one line, the traceback with --debug
        return _fail(prog, exc, debug, EXIT_INTERNAL,
                     f"internal error: {type(exc).__name__}: {' '.join(_message(exc).split())} (rerun with --debug for the traceback)")


def _fail(prog: str, exc: BaseException, debug: bool, status: int, text: str | None = None) -> int:
    if debug:
        traceback.print_exception(exc)
    print(f"{prog}: error: {text or _message(exc)}", file=sys.stderr)
    return status


def entry() -> None:
    """The ``bmdp-mc`` console script: :func:`main`, then exit with its status.

    After Ctrl-C the process ends with ``os._exit(130)``: a plain ``sys.exit`` would let CPython turn
    the exit into death by SIGINT whenever the interrupt had passed through an ``eval`` in a library
    being imported, so the status would depend on where the Ctrl-C landed. Once :func:`main` has
    returned, SIGINT is ignored: the command is done, and a Ctrl-C while Python shuts down (which puts
    back the default action of a signal it handles, so the process would die by it, silently)
    interrupts nothing.
    """
    status = EXIT_INTERRUPTED  # kept if a KeyboardInterrupt escapes main (a second Ctrl-C in its handlers)
    try:
        status = main()
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except KeyboardInterrupt:  # between main's return and the line above: the command had finished
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if status == EXIT_INTERRUPTED:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    entry()
