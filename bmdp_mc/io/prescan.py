"""Checks of PRISM-language and DRN text made before Storm sees it, for inputs Storm mishandles.

Storm's PRISM parser folds constant sub-expressions as exact rationals and kills the process (SIGFPE)
on a division by zero such as ``[0.3, 0/0]``, ``1/(w-w)`` or ``mod(3, 0)``; its DRN parser reads the
bound ``inf`` silently as 0 and aborts with a bare "label init is invalid" when no state is initial.
:func:`check_prism_text` and :func:`check_drn_text` find these first and raise
:class:`~bmdp_mc.errors.ModelLoadError` naming the file, line and column. Expressions that depend on
state variables cannot be checked here; the values Storm builds from them are checked afterwards
(:class:`~bmdp_mc.imdp.IMDP` refuses bounds that are not finite numbers in [0, 1]).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import NamedTuple

from ..errors import ModelLoadError

__all__ = ["check_prism_text", "check_drn_text"]

_TOKEN = re.compile(
    r"""(?P<space>\s+|//[^\n]*)
      | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
      | (?P<name>[A-Za-z_][A-Za-z0-9_]*'?)
      | (?P<string>"[^"\n]*")
      | (?P<op>->|<=|>=|!=|=>|<=>|\.\.|.)""",
    re.VERBOSE,
)


class _Token(NamedTuple):
    kind: str
    text: str
    line: int
    column: int


def _tokens(text: str) -> list[_Token]:
    out, line, line_start = [], 1, 0
    for m in _TOKEN.finditer(text):
        kind = m.lastgroup or "op"
        if kind != "space":
            out.append(_Token(kind, m.group(), line, m.start() - line_start + 1))
        newlines = m.group().count("\n")
        if newlines:
            line += newlines
            line_start = m.start() + m.group().rindex("\n") + 1
    return out


class _Unknown(Exception):
    """The expression is not a constant we can evaluate (it names a variable, or uses other operators)."""


class _Evaluator:
    """Arithmetic on constant expressions (numbers, known constants, + - * /, PRISM's numeric functions).

    Every division or ``mod`` by a constant zero is a :class:`ModelLoadError`, whether or not the rest of
    the expression is constant.
    """

    def __init__(self, tokens: list[_Token], values: dict[str, float], source: str) -> None:
        self.tokens, self.values, self.source = tokens, values, source

    def fail(self, tok: _Token, what: str) -> None:
        raise ModelLoadError(
            f"{self.source}: line {tok.line}, column {tok.column}: {what} (Storm's parser would abort the process)"
        )

    def peek(self, i: int) -> str:
        return self.tokens[i].text if i < len(self.tokens) else ""

    def expr(self, i: int) -> tuple[float, int]:
        value, i = self.term(i)
        while self.peek(i) in ("+", "-"):
            op = self.peek(i)
            rhs, i = self.term(i + 1)
            value = value + rhs if op == "+" else value - rhs
        return value, i

    def term(self, i: int) -> tuple[float, int]:
        value, i = self.unary(i)
        while self.peek(i) in ("*", "/"):
            op, at = self.peek(i), self.tokens[i]
            rhs, i = self.unary(i + 1)
            if op == "*":
                value = value * rhs
            elif rhs == 0:
                self.fail(at, "division by zero in a constant expression")
            else:
                value = value / rhs
        return value, i

    def unary(self, i: int) -> tuple[float, int]:
        if self.peek(i) == "-":
            value, i = self.unary(i + 1)
            return -value, i
        return self.primary(i)

    def primary(self, i: int) -> tuple[float, int]:
        if i >= len(self.tokens):
            raise _Unknown
        tok = self.tokens[i]
        if tok.kind == "number":
            return float(tok.text), i + 1
        if tok.text == "(":
            value, i = self.expr(i + 1)
            if self.peek(i) != ")":
                raise _Unknown
            return value, i + 1
        if tok.kind == "name" and self.peek(i + 1) == "(":
            args, i = [], i + 2
            while True:
                value, i = self.expr(i)
                args.append(value)
                if self.peek(i) == ",":
                    i += 1
                    continue
                if self.peek(i) != ")":
                    raise _Unknown
                return self._call(tok, args), i + 1
        if tok.kind == "name" and tok.text in self.values:
            return self.values[tok.text], i + 1
        raise _Unknown

    def _call(self, tok: _Token, args: list[float]) -> float:
        name = tok.text
        if name == "mod" and len(args) == 2:
            if args[1] == 0:
                self.fail(tok, "mod(..., 0) in a constant expression")
            return math.fmod(args[0], args[1])
        try:
            if name in ("min", "max") and args:
                return (min if name == "min" else max)(args)
            if name in ("floor", "ceil", "round") and len(args) == 1:
                return float({"floor": math.floor, "ceil": math.ceil, "round": round}[name](args[0]))
            if name == "pow" and len(args) == 2:
                return float(args[0] ** args[1])
            if name == "log" and len(args) == 2:
                return math.log(args[0], args[1])
        except (ArithmeticError, ValueError, TypeError):
            pass
        raise _Unknown

    def value_at(self, i: int, parse) -> tuple[float | None, int]:
        """``parse(i)`` -> (value, next index), or (None, i + 1) when the expression is not constant."""
        try:
            return parse(i)
        except (_Unknown, ArithmeticError, ValueError, RecursionError):
            return None, i + 1


def check_prism_text(text: str, source: str, constants: Mapping[str, object] | None = None) -> None:
    """Raise :class:`ModelLoadError` for a PRISM-language file Storm would crash on or misread: a
    division (or ``mod``) by a constant zero anywhere, or a constant interval bound ``[l, u]`` that is
    not a finite number in [0, 1]. ``constants`` are the values given for undefined constants."""
    tokens = _tokens(text)
    _check_depth(tokens, source)
    values = {k: float(v) for k, v in (constants or {}).items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    ev = _Evaluator(tokens, values, source)
    # constants and formulas defined in the file, in order (later ones may use earlier ones)
    for i, tok in enumerate(tokens):
        if tok.text in ("const", "formula"):
            j = i + 1
            if ev.peek(j) in ("int", "double", "bool"):
                j += 1
            if j < len(tokens) and tokens[j].kind == "name" and ev.peek(j + 1) == "=":
                value, end = ev.value_at(j + 2, ev.expr)
                if value is not None and ev.peek(end) == ";":
                    values.setdefault(tokens[j].text, value)
    for i, tok in enumerate(tokens):
        if tok.text == "/":
            ev.value_at(i + 1, _checked_divisor(ev, tok))
        elif tok.text == "mod" and ev.peek(i + 1) == "(":
            ev.value_at(i, ev.primary)
        elif tok.text == "[" and i > 0 and tokens[i - 1].text in ("->", "+"):
            _check_interval(ev, i)


#: Deepest nesting of parentheses and brackets accepted (Storm's parser runs on a 1 GiB stack, enough
#: for about twice as many).
MAX_DEPTH = 100_000


def _check_depth(tokens: list[_Token], source: str) -> None:
    depth = 0
    for tok in tokens:
        if tok.text in ("(", "["):
            depth += 1
            if depth > MAX_DEPTH:
                raise ModelLoadError(f"{source}: line {tok.line}, column {tok.column}: expressions nested more "
                                     f"than {MAX_DEPTH:,} deep (Storm's parser would overflow its stack)")
        elif tok.text in (")", "]"):
            depth -= 1


def _checked_divisor(ev: _Evaluator, slash: _Token):
    def parse(i: int) -> tuple[float, int]:
        value, end = ev.unary(i)
        if value == 0:
            ev.fail(slash, "division by zero in a constant expression")
        return value, end

    return parse


def _check_interval(ev: _Evaluator, i: int) -> None:
    """An interval update ``[l, u] : ...`` at token ``i``: constant bounds must be finite numbers in [0, 1]."""
    lo, j = ev.value_at(i + 1, ev.expr)
    if lo is None or ev.peek(j) != ",":
        return
    hi, k = ev.value_at(j + 1, ev.expr)
    if hi is None or ev.peek(k) != "]" or ev.peek(k + 1) != ":":
        return
    tok = ev.tokens[i]
    for value in (lo, hi):
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ModelLoadError(
                f"{ev.source}: line {tok.line}, column {tok.column}: interval bound {value!r} is not a "
                "probability (a finite number in [0, 1])"
            )


_DRN_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_DRN_RATIONAL = re.compile(r"[+-]?\d+/\d+")
_DRN_BRANCH = re.compile(r"\s*(\d+)\s*:\s*(.*?)\s*")


def _drn_value(text: str) -> float | None:
    if _DRN_NUMBER.fullmatch(text):
        return float(text)
    if _DRN_RATIONAL.fullmatch(text):
        num, den = text.split("/")
        return int(num) / int(den) if int(den) else None
    return None


def check_drn_text(text: str, source: str) -> None:
    """Raise :class:`ModelLoadError` for a DRN file Storm would misread or reject without saying where:
    a probability or interval bound of a ``double``/``double-interval`` model that is not a finite
    decimal (or rational) in [0, 1] (Storm reads ``inf`` as 0), an interval with lower > upper, or no
    state marked ``init``."""
    value_type = None
    section = None
    states = initial = 0
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("//", 1)[0].strip()
        if not line:
            continue
        if line.startswith("@"):
            section, _, rest = line.partition(":") if ":" in line else (line.split()[0], "", "")
            if section == "@value_type" and rest.strip():
                value_type = rest.strip()
            continue
        if section == "@value_type":
            value_type = line
        if section != "@model":
            continue
        words = line.split()
        if words[0] == "state":
            states += 1
            initial += "init" in words[2:]
            continue
        branch = _DRN_BRANCH.fullmatch(line)
        if branch is None or value_type not in ("double", "double-interval"):
            continue
        value = branch.group(2)
        parts = value[1:-1].split(",") if value.startswith("[") and value.endswith("]") else [value]
        numbers = [_drn_value(p.strip()) for p in parts]
        for p, x in zip(parts, numbers):
            if x is None or not (math.isfinite(x) and 0.0 <= x <= 1.0):
                raise ModelLoadError(
                    f"{source}: line {no}: probability {p.strip()!r} is not a finite number in [0, 1]"
                )
        if len(numbers) == 2 and numbers[0] > numbers[1]:
            raise ModelLoadError(f"{source}: line {no}: interval {value} has lower bound > upper bound")
    if states and not initial:
        raise ModelLoadError(f"{source}: no initial state (mark one 'state' line of @model with 'init')")
