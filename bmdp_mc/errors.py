"""Exception types of bmdp_mc.

Every error a user can cause derives from :class:`BmdpError`; the CLI prints its message on one line
and exits with status 2.
"""

from __future__ import annotations

__all__ = [
    "BmdpError",
    "InvalidModelError",
    "ModelLoadError",
    "PropertyError",
    "LTLError",
    "LTLSyntaxError",
    "NotCoSafeError",
    "WorkspaceError",
    "AbstractionFileError",
    "UsageError",
    "ResourceError",
    "ClusterError",
    "MAX_LINE",
    "message_lines",
]

#: Longest error line printed (longer ones are cut, ending in " ...").
MAX_LINE = 1000


def message_lines(text: str) -> str:
    """An error message as printed on stderr: one line per problem (a workspace lists each of its problems
    on a line of its own), whitespace collapsed within each, each at most :data:`MAX_LINE` characters
    (Storm quotes whole expressions)."""
    lines = (" ".join(line.split()) for line in text.splitlines() if line.strip())
    return "\n".join(line if len(line) <= MAX_LINE else line[:MAX_LINE - 5] + " ..." for line in lines)


class BmdpError(Exception):
    """Base class of all errors caused by bad input to bmdp_mc."""


class InvalidModelError(BmdpError, ValueError):
    """An interval MDP violates an invariant; the message names the state and action."""


class ModelLoadError(BmdpError):
    """A model file could not be read or converted."""


class PropertyError(BmdpError, ValueError):
    """A property string is malformed or does not fit the model."""


class LTLError(BmdpError, ValueError):
    """Base class of errors in LTL formulas."""


class LTLSyntaxError(LTLError):
    """A formula does not parse; carries ``line``, ``column``, the offending ``text`` and ``expected``."""

    def __init__(self, message: str, *, line: int, column: int, text: str = "", expected: tuple[str, ...] = ()):
        super().__init__(message)
        self.line = line
        self.column = column
        self.text = text
        self.expected = expected


class NotCoSafeError(LTLError):
    """A formula parses but is not syntactically co-safe; carries the ``operator`` and its ``column``."""

    def __init__(self, message: str, *, operator: str, column: int):
        super().__init__(message)
        self.operator = operator
        self.column = column


class WorkspaceError(BmdpError, ValueError):
    """A workspace description is invalid; the message names the problem."""


class AbstractionFileError(BmdpError):
    """An abstraction file is unreadable, of another format version, or corrupt."""


class UsageError(BmdpError, ValueError):
    """The command line asks for something impossible (an output path that is an input, a bad option value)."""


class ResourceError(BmdpError):
    """Work refused before it starts because it would exceed a memory, time or size budget; the message
    gives the estimate and the option that raises the budget."""


class ClusterError(BmdpError):
    """A Dask cluster that cannot be used: not installed, not reachable, no worker, or workers running
    other versions than this machine; the message says which and what to do."""
