"""Parsing co-safe LTL text into :class:`~bmdp_mc.ltl.ast.Formula` trees.

The grammar is ``grammars/cosafe_ltl.lark`` (shipped as package data of ``bmdp_mc.grammars``), and
``grammars/cosafe_ltl_prism.lark`` for PRISM's operator precedence (``parse(text, precedence="prism")``:
X F G apply to everything up to the next U R W M, U R W M are non-associative, ``=>`` is looser than
``<=>``, both left-associative; this is how Storm reads the path formula of ``P=? [...]``).  Every
syntax problem becomes one :class:`~bmdp_mc.errors.LTLSyntaxError` naming line, column, the offending
text and what was expected.
"""

from __future__ import annotations

import functools
import importlib.resources
from pathlib import Path

import lark
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from ..errors import LTLSyntaxError
from .ast import (
    And, Const, Finally, Formula, Globally, Iff, Implies, Next, Not, Or, Prop, Release,
    StrongRelease, Until, WeakUntil,
)
from .nnf import check_cosafe

__all__ = ["parse", "parse_tree", "build_formula", "MAX_NESTING", "PRECEDENCES"]

#: Deepest nesting of operators and parentheses accepted (like Python's limit on nested parentheses).
MAX_NESTING = 200

_UNARY = {"!": Not, "X": Next, "F": Finally, "G": Globally}
_BINARY = {"U": Until, "R": Release, "W": WeakUntil, "M": StrongRelease, "->": Implies, "=>": Implies, "<->": Iff,
           "<=>": Iff}

#: The readings :func:`parse` offers, and the grammar file of each.
PRECEDENCES = {"standard": "cosafe_ltl.lark", "prism": "cosafe_ltl_prism.lark"}

#: How terminals are named in "expected one of" lists.
_TERMINAL_NAMES = {
    "IDENT": "proposition", "LABEL": '"label"', "TRUE": "true", "FALSE": "false", "LPAR": "'('",
    "RPAR": "')'", "NOT": "'!'", "UNOP": "X F G", "BINOP": "U R W M", "AND": "'&'", "OR": "'|'",
    "IMP": "'->' '=>'", "IFF": "'<->' '<=>'", "$END": "end of input",
}


def _grammar_text(name: str = "cosafe_ltl.lark") -> str:
    try:
        return importlib.resources.files("bmdp_mc.grammars").joinpath(name).read_text()
    except ModuleNotFoundError:  # running from a source checkout that is not installed
        return (Path(__file__).resolve().parents[2] / "grammars" / name).read_text()


@functools.cache
def _parser(precedence: str = "standard") -> lark.Lark:
    return lark.Lark(_grammar_text(PRECEDENCES[precedence]), parser="lalr", propagate_positions=False,
                     maybe_placeholders=False)


def parse(text: str, *, cosafe: bool = True, precedence: str = "standard") -> Formula:
    """Parse a syntactically co-safe LTL formula.

    Parameters
    ----------
    text
        The formula, e.g. ``'(!p9 U (p1 | p3)) & F p9'``; see docs/ltl.md for the syntax.
    cosafe
        Check syntactic co-safety (default); ``False`` accepts any LTL formula of the grammar.
    precedence
        ``"standard"`` (default): unary operators bind tightest, then U R W M (right-associative), ``&``,
        ``|``, ``->``, ``<->`` (``F a & b`` is ``(F a) & b``).  ``"prism"``: PRISM's precedence, as Storm
        reads ``P=? [...]``: X F G apply to everything to their right up to the next U R W M or closing
        parenthesis (``F a & b`` is ``F (a & b)``, ``a U b & c`` is ``a U (b & c)``), U R W M are
        non-associative (``a U b U c`` is a syntax error), and ``=>`` is looser than ``<=>``, both
        left-associative.  ``=>``/``->`` and ``<=>``/``<->`` are two spellings of one operator in both.

    Returns
    -------
    Formula
        The syntax tree as written (``->``, ``G`` etc. kept); :func:`bmdp_mc.ltl.nnf.normalise` gives
        the negation normal form.

    Raises
    ------
    LTLSyntaxError
        The text does not parse (or nests more than :data:`MAX_NESTING` levels).
    NotCoSafeError
        The formula parses but is not syntactically co-safe (and ``cosafe`` is true).
    ValueError
        ``precedence`` is not one of :data:`PRECEDENCES`.
    """
    formula = build_formula(parse_tree(text, precedence))
    if cosafe:
        check_cosafe(formula)
    return formula


def parse_tree(text: str, precedence: str = "standard") -> lark.Tree:
    """The lark parse tree of ``text`` under ``precedence`` (:class:`LTLSyntaxError` if it does not parse)."""
    if precedence not in PRECEDENCES:
        raise ValueError(f"unknown precedence {precedence!r}; expected one of: {', '.join(PRECEDENCES)}")
    if not isinstance(text, str):
        raise LTLSyntaxError(f"syntax error at line 1, column 1: expected a formula string, got "
                             f"{type(text).__name__}", line=1, column=1)
    try:
        return _parser(precedence).parse(text)
    except UnexpectedInput as exc:
        raise _syntax_error(exc, text, precedence) from None


def _describe(exc: UnexpectedInput, text: str) -> tuple[str, str, tuple[str, ...]]:
    """What went wrong, the offending text and the expected terminals."""
    if isinstance(exc, UnexpectedCharacters):
        char = text[exc.pos_in_stream] if 0 <= exc.pos_in_stream < len(text) else ""
        return f"unexpected character {char!r}", char, _expected(exc.allowed or ())
    if isinstance(exc, UnexpectedToken) and exc.token.type != "$END":
        return f"unexpected {str(exc.token)!r}", str(exc.token), _expected(exc.accepts or exc.expected)
    if isinstance(exc, UnexpectedToken):
        return "unexpected end of input", "", _expected(exc.accepts or exc.expected)
    return "unexpected end of input", "", ()


def _expected(names) -> tuple[str, ...]:
    return tuple(sorted({_TERMINAL_NAMES.get(name, name) for name in names}))


def _syntax_error(exc: UnexpectedInput, text: str, precedence: str = "standard") -> LTLSyntaxError:
    line, column = getattr(exc, "line", None), getattr(exc, "column", None)
    at_end = isinstance(exc, UnexpectedToken) and exc.token.type == "$END"
    if at_end or not isinstance(line, int) or line < 1 or not isinstance(column, int):
        line = text.count("\n") + 1
        column = len(text) - (text.rfind("\n") + 1) + 1
    what, offending, expected = _describe(exc, text)
    message = f"syntax error at line {line}, column {column}: {what}"
    if expected:
        message += "; expected one of: " + ", ".join(expected)
    if precedence == "prism" and isinstance(exc, UnexpectedToken) and exc.token.type == "BINOP":
        message += " (U R W M are non-associative in PRISM's precedence: add parentheses)"
    return LTLSyntaxError(message, line=line, column=column, text=offending, expected=expected)


def build_formula(tree: lark.Tree) -> Formula:
    """The formula of a parse tree, built without recursion (so depth is checked, not overflowed)."""
    # Post-order traversal: (node, depth, children visited?)
    stack: list[tuple[object, int, bool]] = [(tree, 0, False)]
    values: list[Formula] = []
    while stack:
        node, depth, visited = stack.pop()
        if isinstance(node, lark.Token):
            values.append(_leaf(node))
            continue
        if depth > MAX_NESTING:
            token = _first_token(node)
            raise LTLSyntaxError(
                f"syntax error at line {token.line}, column {token.column}: formula nested more than "
                f"{MAX_NESTING} levels deep", line=token.line, column=token.column, text=str(token))
        if not visited:
            stack.append((node, depth, True))
            inner = depth + (node.data not in _TRANSPARENT)
            for child in reversed(node.children):
                if not (isinstance(child, lark.Token) and child.type in _OPERATOR_TOKENS):
                    stack.append((child, inner, False))
            continue
        operands = sum(1 for c in node.children if not (isinstance(c, lark.Token) and c.type in _OPERATOR_TOKENS))
        args = values[len(values) - operands:]
        del values[len(values) - operands:]
        values.append(_combine(node, args))
    (result,) = values
    return result


#: Rules that wrap a single atom or the whole formula and do not count as nesting.
_TRANSPARENT = {"start", "ident", "label", "constant"}
_OPERATOR_TOKENS = {"IFF", "IMP", "OR", "AND", "BINOP", "NOT", "UNOP", "LPAR", "RPAR"}


def _first_token(node: lark.Tree) -> lark.Token:
    while isinstance(node, lark.Tree):
        node = node.children[0]
    return node


def _leaf(token: lark.Token) -> Formula:
    pos = {"line": token.line, "column": token.column}
    if token.type == "TRUE":
        return Const(True, **pos)
    if token.type == "FALSE":
        return Const(False, **pos)
    if token.type == "LABEL":
        return Prop(str(token)[1:-1], **pos)
    return Prop(str(token), **pos)


def _combine(node: lark.Tree, args: list[Formula]) -> Formula:
    ops = [c for c in node.children if isinstance(c, lark.Token) and c.type in _OPERATOR_TOKENS]
    kind = node.data
    if kind in ("start", "group", "ident", "label", "constant"):
        (arg,) = args
        return arg
    if kind in ("negation", "temporal"):
        op = ops[0]
        return _UNARY[str(op)](args[0], line=op.line, column=op.column)
    if kind == "conj":
        return And(tuple(args), line=ops[0].line, column=ops[0].column)
    if kind == "disj":
        return Or(tuple(args), line=ops[0].line, column=ops[0].column)
    if kind in ("iff", "imp_left"):  # left-associative chains (imp_left: PRISM's =>)
        result = args[0]
        for op, arg in zip(ops, args[1:]):
            result = _BINARY[str(op)](result, arg, line=op.line, column=op.column)
        return result
    if kind in ("imp", "binary"):
        op = ops[0]
        return _BINARY[str(op)](args[0], args[1], line=op.line, column=op.column)
    raise AssertionError(f"unknown grammar rule {kind}")

