"""Immutable syntax trees of LTL formulas, printed back in the input syntax.

Equality and hashing are structural (hashes are cached, so shared subtrees stay cheap); the source position (``line``, ``column``) of the operator a node
came from is carried along for error messages but ignored by ``==``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields

__all__ = [
    "Formula", "Const", "Prop", "Unary", "Binary", "NAry", "Not", "And", "Or", "Implies", "Iff",
    "Next", "Finally", "Globally", "Until", "Release", "WeakUntil", "StrongRelease",
    "TRUE", "FALSE", "KEYWORDS",
]

#: Words that are operators or constants, never bare proposition names.
KEYWORDS = frozenset({"true", "false", "X", "F", "G", "U", "R", "W", "M"})
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

#: Per node class, the names of the fields that equality compares.
_COMPARED: dict[type, tuple[str, ...]] = {}

# Precedence levels used for printing, loosest first.
_IFF, _IMP, _OR, _AND, _BIN, _UNARY, _ATOM = range(7)


@dataclass(frozen=True, eq=False)
class Formula:
    """Base class of all formula nodes; ``str(f)`` is parseable input syntax."""

    line: int = field(default=0, kw_only=True, compare=False, repr=False)
    column: int = field(default=0, kw_only=True, compare=False, repr=False)

    @property
    def children(self) -> tuple[Formula, ...]:
        """The direct subformulas."""
        return ()

    @property
    def propositions(self) -> tuple[str, ...]:
        """The sorted names of the propositions that occur in the formula."""
        names: set[str] = set()
        stack: list[Formula] = [self]
        while stack:
            node = stack.pop()
            if isinstance(node, Prop):
                names.add(node.name)
            stack.extend(node.children)
        return tuple(sorted(names))

    def __str__(self) -> str:
        return _show(self)

    def _key(self) -> tuple:
        names = _COMPARED.get(type(self))
        if names is None:
            names = _COMPARED[type(self)] = tuple(f.name for f in fields(self) if f.compare)
        return tuple(getattr(self, name) for name in names)

    def __eq__(self, other: object) -> bool:
        if self is other:
            return True
        if type(self) is not type(other):
            return NotImplemented if not isinstance(other, Formula) else False
        return hash(self) == hash(other) and self._key() == other._key()

    def __hash__(self) -> int:
        cached = self.__dict__.get("_hash")
        if cached is None:
            cached = hash((type(self).__name__, self._key()))
            object.__setattr__(self, "_hash", cached)
        return cached

    @property
    def level(self) -> int:
        """Precedence level for printing (loosest first): operands at a looser level are bracketed."""
        return _ATOM


@dataclass(frozen=True, eq=False)
class Const(Formula):
    """``true`` or ``false``."""

    value: bool

    def __str__(self) -> str:
        return "true" if self.value else "false"


@dataclass(frozen=True, eq=False)
class Prop(Formula):
    """An atomic proposition (an identifier or a quoted PRISM label, which name the same thing)."""

    name: str

    def __str__(self) -> str:
        if _IDENT.match(self.name) and self.name not in KEYWORDS:
            return self.name
        return f'"{self.name}"'


@dataclass(frozen=True, eq=False)
class Unary(Formula):
    """An operator of one operand; ``symbol`` is its operator as printed."""

    arg: Formula
    symbol = ""

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.arg,)

    @property
    def level(self) -> int:
        return _UNARY


@dataclass(frozen=True, eq=False)
class Not(Unary):
    """``!arg``."""

    symbol = "!"


@dataclass(frozen=True, eq=False)
class Next(Unary):
    """``X arg``."""

    symbol = "X"


@dataclass(frozen=True, eq=False)
class Finally(Unary):
    """``F arg``."""

    symbol = "F"


@dataclass(frozen=True, eq=False)
class Globally(Unary):
    """``G arg``."""

    symbol = "G"


@dataclass(frozen=True, eq=False)
class NAry(Formula):
    """An associative operator of two or more operands (``&``, ``|``); ``symbol`` as printed."""

    args: tuple[Formula, ...]
    symbol = ""

    @property
    def children(self) -> tuple[Formula, ...]:
        return self.args


@dataclass(frozen=True, eq=False)
class And(NAry):
    """Conjunction of two or more subformulas."""

    symbol = "&"

    @property
    def level(self) -> int:
        return _AND


@dataclass(frozen=True, eq=False)
class Or(NAry):
    """Disjunction of two or more subformulas."""

    symbol = "|"

    @property
    def level(self) -> int:
        return _OR


@dataclass(frozen=True, eq=False)
class Binary(Formula):
    """An operator of two operands (``->``, ``<->``, the binary temporal ones); ``symbol`` as printed."""

    left: Formula
    right: Formula
    symbol = ""

    @property
    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)

    @property
    def level(self) -> int:
        return _BIN


@dataclass(frozen=True, eq=False)
class Implies(Binary):
    """``left -> right``."""

    symbol = "->"

    @property
    def level(self) -> int:
        return _IMP


@dataclass(frozen=True, eq=False)
class Iff(Binary):
    """``left <-> right``."""

    symbol = "<->"

    @property
    def level(self) -> int:
        return _IFF


@dataclass(frozen=True, eq=False)
class Until(Binary):
    """``left U right``: right eventually holds, left holds until then."""

    symbol = "U"


@dataclass(frozen=True, eq=False)
class Release(Binary):
    """``left R right``: right holds up to and including the first point where left holds."""

    symbol = "R"


@dataclass(frozen=True, eq=False)
class WeakUntil(Binary):
    """``left W right``: ``left U right`` or ``G left``."""

    symbol = "W"


@dataclass(frozen=True, eq=False)
class StrongRelease(Binary):
    """``left M right``: ``left R right`` and ``F left``."""

    symbol = "M"


TRUE = Const(True)
FALSE = Const(False)


def _wrap(node: Formula, minimum: int) -> str:
    text = _show(node)
    return f"({text})" if node.level < minimum else text


def _show(node: Formula) -> str:
    if isinstance(node, (Const, Prop)):
        return str(node)
    if isinstance(node, Unary):
        inner = _wrap(node.arg, _UNARY)
        if isinstance(node, Not) or inner.startswith("("):
            return f"{node.symbol}{inner}"
        return f"{node.symbol} {inner}"
    if isinstance(node, NAry):
        # binary temporal operands are bracketed too, for readability: (a U b) & c
        return f" {node.symbol} ".join(_wrap(arg, _BIN + 1) for arg in node.args)
    if isinstance(node, Binary):
        level = node.level
        if isinstance(node, Iff):  # left-associative
            left, right = _wrap(node.left, level), _wrap(node.right, level + 1)
        else:  # right-associative
            left, right = _wrap(node.left, level + 1), _wrap(node.right, level)
        return f"{left} {node.symbol} {right}"
    raise TypeError(f"not a formula node: {node!r}")
