"""PRISM expressions over a model's states: ``s=2 | s=4``, ``"a" & !"b"``, ``x<3``, ``true``, ``N-1``.

:func:`tokenize` splits PRISM text into :class:`Token` s (shared with :mod:`bmdp_mc.properties` and
:mod:`bmdp_mc.props_file`); :class:`ExpressionParser` reads one expression from a token list and stops at
the first token that cannot continue it (so a path formula ``"a" U<=k "b"`` is read piece by piece).

Operators, loosest first, as in PRISM: ``c ? a : b``, ``=>``, ``<=>``, ``|``, ``&``, ``!``, the relations
``= != < <= > >=``, ``+ -``, ``* /``, unary ``-``. Atoms: integer and decimal literals, ``true``,
``false``, quoted labels, identifiers (state variables or constants), parentheses and PRISM's functions
``min(a, b, ...)``, ``max(a, b, ...)``, ``floor(x)``, ``ceil(x)``, ``round(x)``, ``pow(x, y)``,
``mod(i, n)`` and ``log(x, b)`` (also written ``func(min, a, b)``).

:meth:`StateFormula.states` evaluates an expression on every state at once (numpy arrays): variables
are the model's state valuations (:attr:`bmdp_mc.imdp.IMDP.state_values`), labels its label masks,
constants scalars. A name that is none of these is a :class:`~bmdp_mc.errors.PropertyError` naming it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .errors import PropertyError

__all__ = ["Token", "tokenize", "ExpressionParser", "ExpressionSyntaxError", "StateFormula", "parse_state_formula",
           "constant_value", "prism_formulas"]

_TOKEN = re.compile(
    r"""\s*(?:(?P<num>\d+\.\d*(?:[eE][+-]?\d+)?|\d*\.\d+(?:[eE][+-]?\d+)?|\d+(?:[eE][+-]?\d+)?)
        |(?P<label>"[^"\n]*")
        |(?P<id>[A-Za-z_][A-Za-z0-9_]*)
        |(?P<op><=>|=>|<=|>=|!=|[=<>!&|+\-*/()\[\]{}?:;,]))""",
    re.VERBOSE,
)


@dataclass(frozen=True)
class Token:
    """One token: ``kind`` in ``num``, ``label`` (text without quotes), ``id``, ``op``, ``end``; ``pos`` its offset."""

    kind: str
    text: str
    pos: int


class ExpressionSyntaxError(PropertyError):
    """Text that does not read as an expression: ``reason`` (what was expected), ``found`` (what stands
    there instead) at offset ``position`` of ``source``, the text read (a query, or a whole file)."""

    def __init__(self, message: str, *, source: str, position: int, reason: str, found: str):
        super().__init__(message)
        self.source, self.position, self.reason, self.found = source, position, reason, found


def tokenize(text: str) -> list[Token]:
    """The tokens of ``text`` followed by an ``end`` token; an unknown character is an
    :class:`ExpressionSyntaxError`."""
    tokens, pos = [], 0
    while True:
        while pos < len(text) and text[pos].isspace():
            pos += 1
        if pos == len(text):
            tokens.append(Token("end", "", pos))
            return tokens
        match = _TOKEN.match(text, pos)
        if match is None or match.end() == pos:
            raise ExpressionSyntaxError(f"unexpected character {text[pos]!r} at column {pos + 1} of {text!r}",
                                        source=text, position=pos, reason="unexpected character",
                                        found=repr(text[pos]))
        kind = match.lastgroup
        value = match[kind]
        start = match.start(kind)
        tokens.append(Token(kind, value[1:-1] if kind == "label" else value, start))
        pos = match.end()


# AST nodes are tuples: ("num", value) ("bool", b) ("id", name) ("label", name) ("not", e) ("neg", e)
# ("bin", op, a, b) ("ite", c, a, b) ("call", function, arg, ...).
_LEVELS = (("=>",), ("<=>",), ("|",), ("&",))
_RELATIONS = ("=", "!=", "<", "<=", ">", ">=")


class ExpressionParser:
    """Recursive-descent reader of PRISM expressions over a token list, from position ``pos``."""

    def __init__(self, tokens: list[Token], source: str, pos: int = 0):
        self.tokens, self.source, self.pos = tokens, source, pos

    @property
    def peek(self) -> Token:
        return self.tokens[self.pos]

    def accept(self, *ops: str) -> Token | None:
        """Consume and return the next token if it is one of the operators ``ops``."""
        tok = self.peek
        if tok.kind == "op" and tok.text in ops:
            self.pos += 1
            return tok
        return None

    def expect(self, op: str) -> Token:
        tok = self.accept(op)
        if tok is None:
            self.fail(f"expected {op!r}")
        return tok

    def fail(self, what: str):
        tok = self.peek
        found = "the end" if tok.kind == "end" else repr(tok.text)
        raise ExpressionSyntaxError(f"cannot parse {self.source.strip()!r}: {what} at column {tok.pos + 1}, found {found}",
                                    source=self.source, position=tok.pos, reason=what, found=found)

    def expression(self, *, relations: bool = True) -> tuple:
        """One expression (``relations=False``: an arithmetic one, as in a step bound ``F<=k-1``)."""
        if not relations:
            return self._additive()
        cond = self._binary(0)
        if self.accept("?"):
            a = self.expression()
            self.expect(":")
            return ("ite", cond, a, self.expression())
        return cond

    def _binary(self, level: int) -> tuple:
        if level == len(_LEVELS):
            return self._not()
        left = self._binary(level + 1)
        while (tok := self.accept(*_LEVELS[level])) is not None:
            left = ("bin", tok.text, left, self._binary(level + 1))
        return left

    def _not(self) -> tuple:
        if self.accept("!"):
            return ("not", self._not())
        return self._relation()

    def _relation(self) -> tuple:
        left = self._additive()
        while (tok := self.accept(*_RELATIONS)) is not None:
            left = ("bin", tok.text, left, self._additive())
        return left

    def _additive(self) -> tuple:
        left = self._term()
        while (tok := self.accept("+", "-")) is not None:
            left = ("bin", tok.text, left, self._term())
        return left

    def _term(self) -> tuple:
        left = self._unary()
        while (tok := self.accept("*", "/")) is not None:
            left = ("bin", tok.text, left, self._unary())
        return left

    def _unary(self) -> tuple:
        if self.accept("-"):
            return ("neg", self._unary())
        return self._atom()

    def _atom(self) -> tuple:
        tok = self.peek
        if tok.kind == "num":
            self.pos += 1
            is_int = re.fullmatch(r"\d+", tok.text) is not None
            return ("num", int(tok.text) if is_int else float(tok.text))
        if tok.kind == "label":
            self.pos += 1
            return ("label", tok.text)
        if tok.kind == "id":
            self.pos += 1
            if tok.text in ("true", "false"):
                return ("bool", tok.text == "true")
            if self.peek.kind == "op" and self.peek.text == "(" and tok.text in (*_FUNCTIONS, "func"):
                return self._call(tok.text)
            return ("id", tok.text)
        if self.accept("("):
            inner = self.expression()
            self.expect(")")
            return inner
        self.fail("expected a value, a variable, a label or '('")


    def _call(self, name: str) -> tuple:
        self.expect("(")
        if name == "func":
            tok = self.peek
            if tok.kind != "id" or tok.text not in _FUNCTIONS:
                self.fail(f"expected a function name ({', '.join(_FUNCTIONS)})")
            self.pos += 1
            name = tok.text
            self.expect(",")
        args = [self.expression()]
        while self.accept(","):
            args.append(self.expression())
        self.expect(")")
        low, high = _FUNCTIONS[name]
        if not low <= len(args) <= high:
            count = f"{low}" if low == high else f"at least {low}"
            raise PropertyError(f"cannot parse {self.source.strip()!r}: {name} takes {count} argument"
                                f"{'' if low == 1 else 's'}, got {len(args)}")
        return ("call", name, *args)


#: PRISM's functions: name -> (fewest, most) arguments.
_FUNCTIONS = {"min": (2, 1 << 30), "max": (2, 1 << 30), "floor": (1, 1), "ceil": (1, 1), "round": (1, 1),
              "pow": (2, 2), "mod": (2, 2), "log": (2, 2)}


def _call(name: str, args: list) -> object:
    if name == "min":
        return np.minimum.reduce(np.broadcast_arrays(*args)) if len(args) > 2 else np.minimum(*args)
    if name == "max":
        return np.maximum.reduce(np.broadcast_arrays(*args)) if len(args) > 2 else np.maximum(*args)
    if name == "floor":
        return np.floor(args[0]).astype(np.int64)
    if name == "ceil":
        return np.ceil(args[0]).astype(np.int64)
    if name == "round":
        return np.floor(np.add(args[0], 0.5)).astype(np.int64)
    if name == "pow":
        integral = all(np.issubdtype(np.asarray(a).dtype, np.integer) for a in args)
        return np.power(*args) if integral else np.power(np.asarray(args[0], dtype=float), args[1])
    if name == "mod":
        return np.mod(*args)
    return np.log(np.asarray(args[0], dtype=float)) / np.log(args[1])  # log(x, b)


def _names(node: tuple, kind: str) -> list[str]:
    if node[0] == kind:
        return [node[1]]
    return [name for child in node[1:] if isinstance(child, tuple) for name in _names(child, kind)]


def _text(node: tuple) -> str:
    """Canonical PRISM text of an AST (fully parenthesised binary operations)."""
    kind = node[0]
    if kind == "num":
        return repr(node[1])
    if kind == "bool":
        return "true" if node[1] else "false"
    if kind == "id":
        return node[1]
    if kind == "label":
        return f'"{node[1]}"'
    if kind == "not":
        return f"!{_text(node[1])}"
    if kind == "neg":
        return f"-{_text(node[1])}"
    if kind == "ite":
        return f"({_text(node[1])} ? {_text(node[2])} : {_text(node[3])})"
    if kind == "call":
        return f"{node[1]}({', '.join(_text(arg) for arg in node[2:])})"
    return f"({_text(node[2])}{node[1]}{_text(node[3])})"


_ARITH = {"+": np.add, "-": np.subtract, "*": np.multiply, "/": np.true_divide}
_COMPARE = {"=": np.equal, "!=": np.not_equal, "<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal}


def _evaluate(node: tuple, lookup) -> object:
    kind = node[0]
    if kind in ("num", "bool"):
        return node[1]
    if kind in ("id", "label"):
        return lookup(kind, node[1])
    if kind == "not":
        return np.logical_not(_evaluate(node[1], lookup))
    if kind == "neg":
        return np.negative(_evaluate(node[1], lookup))
    if kind == "ite":
        return np.where(_evaluate(node[1], lookup), _evaluate(node[2], lookup), _evaluate(node[3], lookup))
    if kind == "call":
        return _call(node[1], [_evaluate(arg, lookup) for arg in node[2:]])
    op, a, b = node[1], _evaluate(node[2], lookup), _evaluate(node[3], lookup)
    if op in _ARITH:
        return _ARITH[op](a, b)
    if op in _COMPARE:
        return _COMPARE[op](a, b)
    if op == "&":
        return np.logical_and(a, b)
    if op == "|":
        return np.logical_or(a, b)
    if op == "=>":
        return np.logical_or(np.logical_not(a), b)
    return np.equal(np.asarray(a, dtype=bool), np.asarray(b, dtype=bool))  # <=>


@dataclass(frozen=True)
class StateFormula:
    """A PRISM expression evaluated on states: ``text`` as written, ``ast`` its parse tree."""

    text: str
    ast: tuple

    @property
    def label(self) -> str | None:
        """The label name when the formula is a single quoted label, else ``None``."""
        return self.ast[1] if self.ast[0] == "label" else None

    @property
    def labels(self) -> tuple[str, ...]:
        """Labels referred to, in order of first appearance."""
        return tuple(dict.fromkeys(_names(self.ast, "label")))

    @property
    def identifiers(self) -> tuple[str, ...]:
        """Variable and constant names referred to, in order of first appearance."""
        return tuple(dict.fromkeys(_names(self.ast, "id")))

    def to_prism(self) -> str:
        """Canonical PRISM text."""
        return _text(self.ast)

    def states(self, model, constants: Mapping[str, object] | None = None, labels: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        """(n,) bool mask of the states of ``model`` satisfying the formula.

        Names resolve to the model's state variables first, then to ``constants``; quoted labels to
        ``labels`` (e.g. a properties file's own labels, themselves formulas) and then the model's labels.
        """
        constants = constants or {}
        labels = labels or {}

        def lookup(kind: str, name: str):
            if kind == "label":
                if name in labels:
                    return labels[name]
                if name in model.labels:
                    return model.labels[name]
                known = ", ".join(sorted({*model.labels, *labels})) or "none"
                raise PropertyError(f"{self.text.strip()!r}: the model has no label {name!r}; its labels are: {known}")
            if name in model.state_values:
                return model.state_values[name]
            if name in constants:
                value = constants[name]
                if isinstance(value, StateFormula):  # a PRISM formula definition
                    return _evaluate(value.ast, lookup)
                return value
            known = ", ".join(sorted(model.state_values)) or "none"
            raise PropertyError(
                f"{self.text.strip()!r}: unknown variable or undefined constant {name!r}; the model's variables are: {known}"
            )

        with np.errstate(divide="ignore", invalid="ignore"):
            value = np.asarray(_evaluate(self.ast, lookup))
        if value.dtype != bool:
            raise PropertyError(f"{self.text.strip()!r} is not a Boolean expression")
        return np.broadcast_to(value, (model.num_states,)).copy()


def parse_state_formula(text: str) -> StateFormula:
    """Parse a whole string as one expression."""
    tokens = tokenize(text)
    parser = ExpressionParser(tokens, text)
    ast = parser.expression()
    if parser.peek.kind != "end":
        parser.fail("unexpected text after the expression")
    return StateFormula(text.strip(), ast)


def constant_value(ast: tuple, constants: Mapping[str, object], source: str) -> object:
    """Value of an expression over constants only (a step bound, a constant's definition)."""

    def lookup(kind: str, name: str):
        if kind == "id" and name in constants:
            value = constants[name]
            return _evaluate(value.ast, lookup) if isinstance(value, StateFormula) else value
        what = "label" if kind == "label" else "constant"
        raise PropertyError(f"{source.strip()!r}: undefined {what} {name!r} (give it with --const {name}=...)")

    value = _evaluate(ast, lookup)
    return value.item() if isinstance(value, np.generic) else value


_COMMENTS = re.compile(r'("[^"\n]*")|//[^\n]*')
_FORMULA = re.compile(r"\bformula\s+([A-Za-z_][A-Za-z0-9_]*)\s*=([^;]*);")


def prism_formulas(text: str) -> dict[str, StateFormula]:
    """The ``formula name = expression;`` definitions of a PRISM model or properties text, in order.

    In a query (or another formula) the name stands for its expression, evaluated on each state.
    """
    text = _COMMENTS.sub(lambda m: m.group(1) or "", text)
    out: dict[str, StateFormula] = {}
    for name, body in _FORMULA.findall(text):
        try:
            out[name] = parse_state_formula(body)
        except PropertyError as exc:
            raise PropertyError(f"formula {name!r}: {exc}") from None
    return out
