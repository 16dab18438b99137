"""Where bmdp_mc's precedence and PRISM's read the same formula text differently.

bmdp_mc's LTL grammar binds the unary operators tightest (``F a & F b`` is ``(F a) & (F b)``); PRISM and
Storm put X F G below the boolean operators (``F a & F b`` is ``F (a & F b)``, ``a U b & c`` is
``a U (b & c)``).  :func:`prism_ambiguity` tells whether a text is read the same way by both, so that a
PRISM-syntax property is never silently checked as a different formula.

Who reads what (PRISM's ``PrismParser.jj``, and Storm 1.x through stormpy's ``parse_properties``):

* PRISM accepts X F G only at the start of a (parenthesised) formula, of an operand of U W R or after
  another X F G; as an operand of ``! & | => <=>`` they need parentheses.  Its operators are
  ``! & | => <=> U W R X F G``.
* Storm also accepts X F G as operands of ``! & |`` and reads them as PRISM's grammar would if it
  allowed them: they extend to the next U or closing parenthesis.  Its LTL operators are
  ``! & | U X F G`` (no ``=>``, ``<=>``, ``W``, ``R`` in path formulas).
* Both reject ``a U b U c`` (U is non-associative).
"""

from __future__ import annotations

import re

import lark

from ..errors import LTLSyntaxError
from .ast import Const, Formula, Iff, Implies, Not, Prop, Binary, NAry, Unary
from .parser import build_formula, parse, parse_tree

__all__ = ["prism_ambiguity", "precedence_warning", "explicit"]

_QUOTED = re.compile(r'"([A-Za-z_][A-Za-z0-9_]*)"')
#: Rules of the PRISM grammar that are boolean operators (PRISM wants parentheses around X F G there).
_BOOLEAN_RULES = frozenset({"negation", "conj", "disj", "iff", "imp_left"})
#: Operator spellings each tool accepts in a path formula.
_PRISM_SPELLINGS = frozenset({"!", "&", "|", "=>", "<=>", "U", "W", "R", "X", "F", "G"})
_STORM_SPELLINGS = frozenset({"!", "&", "|", "U", "X", "F", "G"})
_OPERATOR_TYPES = frozenset({"NOT", "AND", "OR", "IMP", "IFF", "BINOP", "UNOP"})


def prism_ambiguity(text: str) -> str | None:
    """``None`` if bmdp_mc and PRISM's precedence read ``text`` as the same formula, else why not (one line).

    >>> prism_ambiguity('F "a" & F "b"')
    '\\'F "a" & F "b"\\' reads as (F "a") & (F "b") in bmdp_mc but as F ("a" & (F "b")) in Storm (PRISM needs parentheses there); add parentheses'
    >>> prism_ambiguity('(F "a") & (F "b")') is None
    True

    Both readings are shown fully parenthesised, so either can be pasted back and means the same under
    both precedences.  Text that neither reading parses gives ``None`` (parsing it reports the syntax
    error); co-safety is not checked here.
    """
    try:
        standard: Formula | None = parse(text, cosafe=False)
    except LTLSyntaxError:
        standard = None
    prism_error: LTLSyntaxError | None = None
    try:
        tree = parse_tree(text, "prism")
        prism: Formula | None = build_formula(tree)
    except LTLSyntaxError as exc:
        prism, prism_error = None, exc
    if standard == prism:  # the same tree, or neither parses
        return None
    quoted = frozenset(_QUOTED.findall(text))
    spelling = {"=>": "=>" in text, "<=>": "<=>" in text}
    show = lambda formula: explicit(formula, quoted, prism_arrows=spelling)  # noqa: E731
    head = f"{text.strip()!r} reads as "
    if standard is None:
        head += "nothing in bmdp_mc (a syntax error)"
    else:
        head += f"{show(standard)} in bmdp_mc"
    if prism is None:
        reason = ("U R W M are non-associative there" if "non-associative" in str(prism_error)
                  else str(prism_error))
        return f"{head} but is a syntax error with PRISM's precedence ({reason}); add parentheses"
    return f"{head} but as {show(prism)} {_readers(tree)}; add parentheses"


def precedence_warning(text: str) -> str | None:
    """A one-line warning for formulas in bmdp_mc's own LTL syntax (``dfa``, ``plan --spec``) that PRISM's
    precedence reads differently, naming both readings; ``None`` when both read the same formula.

    The formula is still read bmdp_mc's way; the warning only tells a user who wrote it PRISM's way.
    """
    why = prism_ambiguity(text)
    if why is None:
        return None
    return f"warning: {why.removesuffix('; add parentheses')}; bmdp_mc's reading is used (add parentheses to silence this)"


def _readers(tree: lark.Tree) -> str:
    """Which tools read the text as the PRISM-precedence tree (the others reject it)."""
    spellings = {str(tok) for tok in tree.scan_values(lambda v: isinstance(v, lark.Token))
                 if tok.type in _OPERATOR_TYPES}
    nested = any(isinstance(child, lark.Tree) and child.data == "temporal"
                 for node in tree.iter_subtrees() if node.data in _BOOLEAN_RULES for child in node.children)
    prism = spellings <= _PRISM_SPELLINGS and not nested
    storm = spellings <= _STORM_SPELLINGS
    if prism and storm:
        return "in PRISM and Storm"
    if storm:
        return "in Storm (PRISM needs parentheses there)"
    if prism:
        return "in PRISM"
    return "with PRISM's precedence"


def explicit(formula: Formula, quoted: frozenset[str] | set[str] = frozenset(), *,
             prism_arrows: dict[str, bool] | None = None) -> str:
    """``formula`` with every operand that is not an atom (or a negated atom) in parentheses.

    The text reads as ``formula`` under both precedences; names in ``quoted`` are printed as PRISM labels
    (``"goal"``); ``prism_arrows={"=>": True, "<=>": True}`` spells implication and equivalence PRISM's way.
    """
    arrows = prism_arrows or {}
    if isinstance(formula, Const):
        return str(formula)
    if isinstance(formula, Prop):
        return f'"{formula.name}"' if formula.name in quoted else str(formula)
    if isinstance(formula, Unary):
        arg = formula.arg
        inner = explicit(arg, quoted, prism_arrows=arrows)
        if isinstance(arg, (NAry, Binary)):
            inner = f"({inner})"
        if isinstance(formula, Not):
            return f"!{inner}"
        return f"{formula.symbol} {inner}"
    if isinstance(formula, (NAry, Binary)):
        parts = [_operand(arg, quoted, arrows) for arg in formula.children]
        symbol = formula.symbol
        if isinstance(formula, Implies) and arrows.get("=>"):
            symbol = "=>"
        elif isinstance(formula, Iff) and arrows.get("<=>"):
            symbol = "<=>"
        return f" {symbol} ".join(parts)
    raise TypeError(f"not a formula node: {formula!r}")


def _operand(formula: Formula, quoted, arrows) -> str:
    text = explicit(formula, quoted, prism_arrows=arrows)
    simple = isinstance(formula, (Const, Prop)) or (isinstance(formula, Not) and isinstance(formula.arg, (Const, Prop)))
    return text if simple else f"({text})"
