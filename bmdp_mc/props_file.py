"""PRISM properties files (``.props``): named and unnamed queries, constants and labels.

Accepted items, in any order, separated by whitespace or newlines (a query may span lines):

* ``// comment`` to the end of a line;
* ``const int k = 3;``, ``const double p;`` (undefined: its value must be given), ``const bool b = true;``
  (``int``/``double``/``bool``; without a type: ``int``);
* ``label "near" = s>=4 & "safe";``, usable by the queries after it;
* ``formula near = s>=4;`` (PRISM's formula definitions; a model's own are usable too);
* queries ``Pmax=? [ ... ]``, ``R{"time"}min=? [ F "done" ]``, optionally named ``"p1": Pmax=? [...]``
  and optionally followed by ``;`` (see :mod:`bmdp_mc.properties`).

Anything else is a :class:`~bmdp_mc.errors.PropertyError` naming the file and line.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from .errors import PropertyError
from .properties import Property, parse_property
from .state_formula import ExpressionParser, ExpressionSyntaxError, StateFormula, Token, constant_value, tokenize
from .textfile import read_text

__all__ = ["PropsFile", "read_props_file", "parse_props"]

_COMMENT = re.compile(r'("[^"\n]*")|//[^\n]*')
_TYPES = {"int": int, "double": float, "bool": bool}


@dataclass(frozen=True)
class PropsFile:
    """The contents of a properties file.

    Attributes
    ----------
    properties : the queries in file order (each with its ``name``, ``None`` when unnamed).
    labels : label name -> state formula, the file's own labels in file order.
    constants : values of the file's constants (declared in the file or given).
    formulas : formula name -> expression, the file's ``formula`` definitions.
    lines : the line each query starts on (1-based), in the order of ``properties``.
    """

    properties: tuple[Property, ...]
    labels: dict[str, StateFormula] = field(default_factory=dict)
    constants: dict[str, object] = field(default_factory=dict)
    formulas: dict[str, StateFormula] = field(default_factory=dict)
    lines: tuple[int, ...] = ()


def read_props_file(path: str | os.PathLike, constants: Mapping[str, object] | None = None) -> PropsFile:
    """Read and parse a properties file; ``constants`` give values to undefined ones (and the model's)."""
    path = Path(path)
    text = read_text(path, error=PropertyError, kind="a properties text file")
    try:
        return parse_props(text, constants, source=str(path))
    except RecursionError:
        raise PropertyError(f"{path}: expressions nested too deeply") from None


def parse_props(text: str, constants: Mapping[str, object] | None = None, *, source: str = "properties") -> PropsFile:
    """Parse the text of a properties file (see the module docstring)."""
    text = _COMMENT.sub(lambda m: m.group(1) or "", text)
    known = dict(constants or {})
    given = dict(known)
    file_constants: dict[str, object] = {}
    labels: dict[str, StateFormula] = {}
    formulas: dict[str, StateFormula] = {}
    props: list[Property] = []
    lines: list[int] = []

    def line(pos: int) -> int:
        return text.count("\n", 0, pos) + 1

    def located(exc: PropertyError, pos: int) -> PropertyError:
        """The error at the item starting at ``pos``; a syntax error of the file's own text at its line and column."""
        if isinstance(exc, ExpressionSyntaxError) and exc.source is text:
            if exc.position >= len(text.rstrip()):  # the item runs to the end of the file: where it starts
                return PropertyError(f"{source}:{line(pos)}: {exc.reason}, found the end of the file")
            column = exc.position - text.rfind("\n", 0, exc.position)
            return PropertyError(f"{source}:{line(exc.position)}:{column}: {exc.reason}, found {exc.found}")
        return PropertyError(f"{source}:{line(pos)}: {exc}")

    try:
        tokens = tokenize(text)
    except PropertyError as exc:
        raise located(exc, 0) from None
    parser = ExpressionParser(tokens, text)
    while parser.peek.kind != "end":
        tok = parser.peek
        try:
            if tok.kind == "id" and tok.text == "const":
                name, value = _constant(parser, known, given)
                known[name] = file_constants[name] = value
            elif tok.kind == "id" and tok.text == "formula":
                name, formula = _named_formula(parser, "id", "the formula's name")
                known[name] = formulas[name] = formula
            elif tok.kind == "id" and tok.text == "label":
                name, formula = _named_formula(parser, "label", "a quoted label name")
                labels[name] = formula
            else:
                props.append(_query(parser, text, known))
                lines.append(line(tok.pos))
        except PropertyError as exc:
            raise located(exc, tok.pos) from None
    if not props:
        raise PropertyError(f"{source}: the properties file has no query")
    return PropsFile(tuple(props), labels, file_constants, formulas, tuple(lines))


def _constant(parser: ExpressionParser, known: dict, given: dict) -> tuple[str, object]:
    parser.pos += 1  # const
    kind = "int"
    if parser.peek.kind == "id" and parser.peek.text in _TYPES:
        kind = parser.peek.text
        parser.pos += 1
    tok = parser.peek
    if tok.kind != "id":
        parser.fail("expected the constant's name")
    parser.pos += 1
    name = tok.text
    if parser.accept("="):
        if name in given:
            raise PropertyError(f"constant {name!r} is defined in the file and cannot be given again")
        value = constant_value(parser.expression(), known, f"const {name}")
    elif name in given:
        value = given[name]
    else:
        raise PropertyError(f"undefined constant {name!r}: give it with --const {name}=...")
    parser.expect(";")
    return name, _typed(name, kind, value)


def _typed(name: str, kind: str, value: object) -> object:
    if kind == "bool":
        if not isinstance(value, bool):
            raise PropertyError(f"constant {name!r} is declared bool but its value is {value!r}")
        return value
    if isinstance(value, bool):
        raise PropertyError(f"constant {name!r} is declared {kind} but its value is {value!r}")
    if kind == "int":
        if not float(value).is_integer():
            raise PropertyError(f"constant {name!r} is declared int but its value is {value!r}")
        return int(value)
    return float(value)


def _named_formula(parser: ExpressionParser, kind: str, what: str) -> tuple[str, StateFormula]:
    """``label "name" = expr;`` (``kind`` "label") or ``formula name = expr;`` (``kind`` "id"), after
    its keyword: the name and the formula."""
    parser.pos += 1  # the keyword
    tok = parser.peek
    if tok.kind != kind:
        parser.fail(f"expected {what}")
    parser.pos += 1
    parser.expect("=")
    start = parser.peek.pos
    ast = parser.expression()
    formula = StateFormula(parser.source[start : parser.peek.pos].strip(), ast)
    parser.expect(";")
    return tok.text, formula


def _query(parser: ExpressionParser, text: str, constants: dict) -> Property:
    tokens = parser.tokens
    name = None
    if parser.peek.kind == "label" and tokens[parser.pos + 1].text == ":":
        name = parser.peek.text
        parser.pos += 2
    start = parser.peek
    if start.kind != "id" or start.text[:1] not in ("P", "R"):
        parser.fail("expected a query (P...=? [...] or R...=? [...]), a const or a label declaration")
    depth, i = 0, parser.pos
    while tokens[i].kind != "end":
        if tokens[i].kind == "op" and tokens[i].text == "[":
            depth += 1
        elif tokens[i].kind == "op" and tokens[i].text == "]":
            depth -= 1
            if depth == 0:
                break
        elif tokens[i].kind == "op" and tokens[i].text == ";" and depth == 0:
            break
        i += 1
    if tokens[i].text != "]":
        parser.pos = i
        parser.fail("expected '[path formula]' to close the query")
    end: Token = tokens[i]
    parser.pos = i + 1
    parser.accept(";")
    query = re.sub(r"\s*\n\s*", " ", text[start.pos : end.pos + 1])  # a query spanning lines, on one
    return parse_property(query, constants, name=name)
