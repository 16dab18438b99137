"""PRISM-syntax numerical queries: ``Pmax=? [F "goal"]``, ``Pmin=? [!"trap" U<=k s=4]``, ``R{"time"}min=? [F "done"]``.

:func:`parse_property` turns a query into a frozen :class:`Property`. The operator is ``P`` or
``R{"name"}`` (``R`` alone: the model's only reward structure), followed by PRISM's optimisation
spellings: ``max``/``min`` (the controller maximises / minimises; both resolutions of the intervals are
computed), ``maxmin``, ``maxmax``, ``minmax``, ``minmin`` (the second word fixes nature: ``Pmaxmin`` is
the controller maximising against nature minimising), or nothing (``P=?``: only for models without
nondeterminism). The path formula is kept verbatim (:attr:`Property.path`) and classified:

* ``kind == "reach"``: ``F phi``, ``phi1 U phi2`` and their step-bounded forms ``F<=k``, ``U<=k``
  (``<k`` means ``<=k-1``, as in PRISM's discrete time), the ``phi`` being state formulas
  (:mod:`bmdp_mc.state_formula`) and ``k`` an integer expression over constants;
* ``kind == "pctl"``: ``X phi``, ``G phi``, ``G<=k phi``, ``phi1 W phi2``, ``phi1 R phi2`` and the
  step-bounded ``W<=k``, ``R<=k`` over state formulas (:attr:`Property.temporal` names the operator);
  ``G``, ``W`` and ``R`` are solved by duality (``P[G phi] = 1 - P[F !phi]`` with the controller's and
  nature's optimisation reversed);
* ``kind == "ltl"``: any other ``P`` path formula built from quoted labels, ``true``/``false``,
  parentheses and the operators ``! & | => U F G X R W`` (the co-safe LTL of :mod:`bmdp_mc.ltl`), read
  with PRISM's precedence (as PRISM and Storm read it) and left to the product construction; as in
  PRISM, an atom may also be a state formula (``X F s>=2``), which becomes a label ``__atom0``, ...
  (:attr:`Property.atoms`);
* ``kind == "reward"``: ``R...=? [F phi]``, the expected reward accumulated until ``phi`` is reached;
* ``kind == "ltl_reward"``: ``R...=? [psi]`` with ``psi`` co-safe LTL over quoted labels (``X F "goal"``),
  the expected reward accumulated until ``psi`` is satisfied (through the product);
* ``kind == "cumulative"``: ``R...=? [C<=k]``, the expected reward of the first ``k`` steps.

The head may instead be a bound, ``P>=p [...]``, ``P>p``, ``P<=p``, ``P<p`` (:attr:`Property.bound`): the
query holds at a state when it holds for every controller strategy and every resolution of the
intervals, so ``P>=p`` and ``P>p`` are decided on ``Pmin`` with nature minimising, ``P<=p`` and ``P<p`` on
``Pmax`` with nature maximising.

Everything else is a :class:`~bmdp_mc.errors.PropertyError` naming the query.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Mapping

from .errors import PropertyError
from .state_formula import ExpressionParser, StateFormula, Token, constant_value, tokenize

__all__ = ["Property", "parse_property"]

_LTL = re.compile(r'(?:\s*(?:"[^"]+"|true|false|[()!&|]|<=>|<->|->|=>|<=\s*\d+|[UFGXRWM](?![A-Za-z0-9_])))*\s*')
_OPERATOR = re.compile(r"(?P<q>[PR])(?P<op>max|min)?(?P<nature>max|min)?")
_SPEC = re.compile(r"(?P<op>max|min)(?P<nature>max|min)?")
_RELATIONS = (">=", ">", "<=", "<")


@dataclass(frozen=True)
class Property:
    """A parsed numerical query.

    Attributes
    ----------
    text : the query as written.
    operator : ``"max"`` or ``"min"``, what the controller does with the probability or reward; ``None``
        for ``P=?`` / ``R=?`` (no nondeterminism to resolve).
    path : the path formula between the brackets, stripped.
    kind : ``"reach"``, ``"pctl"``, ``"ltl"``, ``"reward"``, ``"ltl_reward"`` or ``"cumulative"`` (see the module
        docstring).
    target : the target state formula as written (a label's name when it is one quoted label); for
        ``pctl``: the operand of ``X``/``G``, the right operand of ``W``/``R``.
    constraint : the until's left side likewise; ``None`` for plain eventually (and ``true U``); for
        ``pctl``: the left operand of ``W``/``R``.
    temporal : the path operator: ``"F"``, ``"U"``, ``"X"``, ``"G"``, ``"W"`` or ``"R"`` (``None`` for LTL and
        rewards).
    bound : ``(relation, p)`` of a bound query ``P>=p [...]`` (relation ``">="``, ``">"``, ``"<="``, ``"<"``),
        else ``None``.
    steps : step bound ``k`` of ``F<=k``, ``U<=k``, ``C<=k``; ``None`` when unbounded.
    nature : ``"min"`` / ``"max"`` when the spelling fixes nature's resolution (``Pmaxmin`` ...), else ``None``.
    reward : name of the reward structure of an ``R`` query (``None``: the model's only one).
    name : the property's name in a properties file (``"p1": Pmax=? [...]``), else ``None``.
    target_formula, constraint_formula : the parsed state formulas behind ``target`` and ``constraint``.
    atoms, ltl : (LTL kinds) PRISM lets LTL atoms be state formulas (``X F s>=2``); ``ltl`` is the path with
        each such atom written as a label ``"__atom0"``, ``"__atom1"``, ... (``X F "__atom0"``), ``atoms``
        the pairs (label, formula); ``()`` and ``None`` when the path uses quoted labels only.
    """

    text: str
    operator: str | None
    path: str
    kind: str
    target: str | None = None
    constraint: str | None = None
    steps: int | None = None
    nature: str | None = None
    reward: str | None = None
    name: str | None = None
    target_formula: StateFormula | None = None
    constraint_formula: StateFormula | None = None
    temporal: str | None = None
    bound: tuple[str, float] | None = None
    atoms: tuple[tuple[str, StateFormula], ...] = ()
    ltl: str | None = None

    @property
    def maximize(self) -> bool:
        """True unless the controller minimises (``P=?`` counts as maximising: there is nothing to choose)."""
        return self.operator != "min"

    @property
    def ltl_path(self) -> str:
        """The LTL path formula over labels: :attr:`path`, each state-formula atom (``s>=2`` in ``X F s>=2``)
        written as a label ``"__atom<i>"`` (:attr:`atoms` maps these labels to the formulas)."""
        return self.ltl if self.ltl is not None else self.path

    @property
    def quantity(self) -> str:
        """``"P"`` for probabilities, ``"R"`` for rewards."""
        return "R" if self.kind in ("reward", "ltl_reward", "cumulative") else "P"

    @property
    def labels(self) -> tuple[str, ...]:
        """The labels the property refers to, in order of first appearance."""
        if self.kind in ("ltl", "ltl_reward"):
            atoms = dict(self.atoms)
            found = re.findall(r'"([^"]+)"', self.ltl_path)
            return tuple(dict.fromkeys(name for f in found for name in (atoms[f].labels if f in atoms else (f,))))
        formulas = (self.constraint_formula, self.target_formula)
        return tuple(dict.fromkeys(name for f in formulas if f is not None for name in f.labels))

    def with_steps(self, steps: int | None) -> "Property":
        """The same reachability query with step bound ``steps`` (``None`` for unbounded)."""
        if self.kind != "reach":
            raise PropertyError(f"{self.text!r}: only reachability queries have a step bound")
        changed = replace(self, steps=steps)
        return replace(changed, text=changed.to_prism())

    def to_prism(self) -> str:
        """The query in PRISM syntax, the step bound as a number."""
        head = self.quantity
        if self.reward is not None:
            head += f'{{"{self.reward}"}}'
        if self.bound is not None:
            head += f"{self.bound[0]}{self.bound[1]!r}"
        else:
            head += (self.operator or "") + (self.nature or "") + "=?"
        bound = "" if self.steps is None else f"<={self.steps}"
        if self.kind == "pctl":
            if self.temporal in ("X", "G"):
                return f"{head} [{self.temporal}{bound} {self.target_formula.text}]"
            return f"{head} [{self.constraint_formula.text} {self.temporal}{bound} {self.target_formula.text}]"
        if self.kind in ("ltl", "ltl_reward"):
            return f"{head} [{self.path}]"
        if self.kind == "cumulative":
            return f"{head} [C{bound}]"
        target = self.target_formula.text
        if self.constraint_formula is None:
            return f"{head} [F{bound} {target}]"
        return f"{head} [{self.constraint_formula.text} U{bound} {target}]"


def parse_property(text: str, constants: Mapping[str, object] | None = None, *, name: str | None = None) -> Property:
    """Parse a PRISM ``P...=? [...]`` or ``R...=? [...]`` query (see the module docstring for the forms).

    ``constants`` give the values of the constants in step bounds (``F<=k``); ``name`` is kept on the result.
    """
    try:
        return _parse_property(text, constants, name)
    except RecursionError:
        raise PropertyError(f"cannot parse property {text.strip()[:60]!r}...: expressions nested too deeply") from None


def _parse_property(text: str, constants: Mapping[str, object] | None, name: str | None) -> Property:
    constants = constants or {}
    source = text.strip()
    tokens = tokenize(source)
    parser = ExpressionParser(tokens, source)
    quantity, operator, nature, reward, bound = _operator(parser, source, constants)
    open_ = parser.expect("[")
    close = _matching_bracket(tokens, parser.pos - 1, source)
    if tokens[close + 1].kind != "end":
        raise PropertyError(f"cannot parse property {source!r}: unexpected text after ']'")
    path = source[open_.pos + 1 : tokens[close].pos].strip()
    inner = tokens[parser.pos : close] + [_end(tokens[close])]
    base = dict(text=source, operator=operator, path=path, nature=nature, reward=reward, name=name, bound=bound)
    if quantity == "R":
        return _reward_path(inner, path, source, constants, base)
    try:
        return _reach_path(_unwrap(inner), path, source, constants, base)
    except PropertyError as exc:
        if _is_ltl(path) or _atoms_as_labels(inner, source) is not None:
            return _ltl_property("ltl", path, source, base, inner)
        if "undefined constant" in str(exc) or "step bound" in str(exc):
            raise
        raise PropertyError(
            f"cannot parse the path formula {path!r} of {source!r}: expected F phi, phi U phi, X phi, G phi, "
            f"phi W phi, phi R phi, their step-bounded forms F<=k, U<=k, G<=k, W<=k, R<=k (phi a state formula "
            f"such as \"goal\" or s=2 | s=4), or co-safe LTL over quoted labels"
        ) from None


# ---------------------------------------------------------------------- pieces
def _operator(parser: ExpressionParser, source: str, constants) -> tuple:
    """(quantity, controller, nature, reward name, bound) of the ``P...=?`` / ``R{"r"}...=?`` / ``P>=p`` head."""
    expected = f"cannot parse property {source!r}: expected Pmax=? [path formula] or Pmin=? [path formula] (or R...=? [...])"
    tok = parser.peek
    match = _OPERATOR.fullmatch(tok.text) if tok.kind == "id" else None
    if match is None:
        raise PropertyError(expected)
    parser.pos += 1
    quantity, operator, nature, reward = match["q"], match["op"], match["nature"], None
    if quantity == "P" and operator is None and parser.peek.text in _RELATIONS:
        relation = parser.peek.text
        parser.pos += 1
        value = constant_value(parser.expression(relations=False), constants, source)
        if isinstance(value, bool) or not 0.0 <= float(value) <= 1.0:
            raise PropertyError(f"{source!r}: the probability bound must be a number in [0, 1], got {value!r}")
        if parser.peek.text != "[":
            raise PropertyError(expected)
        # robust reading: the bound holds for every strategy and every resolution of the intervals
        operator = nature = "min" if relation in (">=", ">") else "max"
        return quantity, operator, nature, None, (relation, float(value))
    if quantity == "R" and operator is None and parser.accept("{"):
        label = parser.peek
        if label.kind != "label":
            raise PropertyError(f"cannot parse property {source!r}: expected a quoted reward structure name after R{{")
        parser.pos += 1
        reward = label.text
        parser.expect("}")
        spec = parser.peek
        if spec.kind == "id":
            found = _SPEC.fullmatch(spec.text)
            if found is None:
                raise PropertyError(expected)
            parser.pos += 1
            operator, nature = found["op"], found["nature"]
    if parser.accept("=") is None or parser.accept("?") is None or parser.peek.text != "[":
        raise PropertyError(expected + "; or a bound P>=p [path formula]")
    return quantity, operator, nature, reward, None


def _matching_bracket(tokens, start: int, source: str) -> int:
    close = _closing(tokens, start, "[", "]")
    if close < 0:
        raise PropertyError(f"cannot parse property {source!r}: expected Pmax=? [path formula]; no closing ']'")
    return close


def _end(tok: Token) -> Token:
    return Token("end", "", tok.pos)


def _bound(parser: ExpressionParser, constants, source: str) -> int | None:
    """The step bound after ``F``, ``U`` or ``C``: ``<=k``, ``<k`` (= ``<=k-1``) or none."""
    tok = parser.accept("<=", "<")
    if tok is None:
        return None
    value = constant_value(parser.expression(relations=False), constants, source)
    if isinstance(value, bool) or not float(value).is_integer():
        raise PropertyError(f"{source!r}: the step bound must be an integer, got {value!r}")
    steps = int(value) - (tok.text == "<")
    if steps < 0:
        raise PropertyError(f"property {source!r}: step bound < 0 is empty")
    return steps


def _formula(parser: ExpressionParser) -> StateFormula:
    start = parser.peek.pos
    ast = parser.expression()
    end = parser.peek.pos
    return StateFormula(parser.source[start:end].strip(), ast)


def _finish(parser: ExpressionParser) -> None:
    if parser.peek.kind != "end":
        parser.fail("unexpected text in the path formula")


def _unwrap(tokens: list[Token]) -> list[Token]:
    """The tokens without parentheses around the whole path formula (``[(G !s=1)]``)."""
    while (len(tokens) > 2 and tokens[0].text == "(" and tokens[0].kind == "op"
           and _closing(tokens, 0) == len(tokens) - 2):
        tokens = tokens[1:-2] + [_end(tokens[-2])]
    return tokens


def _closing(tokens: list[Token], start: int, opening: str = "(", closing: str = ")") -> int:
    """Index of the token closing the bracket opened at ``start`` (-1 if none)."""
    depth = 0
    for i in range(start, len(tokens)):
        if tokens[i].kind == "op" and tokens[i].text == opening:
            depth += 1
        elif tokens[i].kind == "op" and tokens[i].text == closing:
            depth -= 1
            if depth == 0:
                return i
    return -1


def _reach_path(tokens, path: str, source: str, constants, base: dict) -> Property:
    parser = ExpressionParser(tokens, source)
    constraint = None
    tok = parser.peek
    if tok.kind == "id" and tok.text in ("F", "G", "X"):
        temporal = tok.text
        parser.pos += 1
    else:
        constraint = _formula(parser)
        if not (parser.peek.kind == "id" and parser.peek.text in ("U", "W", "R")):
            parser.fail("expected 'U', 'W' or 'R'")
        temporal = parser.peek.text
        parser.pos += 1
        if temporal == "U" and constraint.ast == ("bool", True):
            constraint = None
    steps = None if temporal == "X" else _bound(parser, constants, source)
    target = _formula(parser)
    _finish(parser)
    if temporal in ("F", "U"):
        temporal = "U" if constraint is not None else "F"
    return Property(
        kind="reach" if temporal in ("F", "U") else "pctl", target=_name(target),
        constraint=None if constraint is None else _name(constraint), steps=steps, target_formula=target,
        constraint_formula=constraint, temporal=temporal, **base,
    )


def _reward_path(tokens, path: str, source: str, constants, base: dict) -> Property:
    parser = ExpressionParser(tokens, source)
    tok = parser.peek
    if tok.kind == "id" and tok.text == "F":
        parser.pos += 1
        if parser.peek.text in ("<=", "<"):
            raise PropertyError(f"{source!r}: a reward query has no step-bounded F; use C<=k for the reward of k steps")
        try:
            target = _formula(parser)
            _finish(parser)
        except PropertyError:
            if not (_is_ltl(path) or _atoms_as_labels(tokens, source) is not None):
                raise
            return _ltl_property("ltl_reward", path, source, base, tokens)
        return Property(kind="reward", target=_name(target), target_formula=target, **base)
    if (_is_ltl(path) or _atoms_as_labels(tokens, source) is not None) and not (tok.kind == "id" and tok.text == "C"):
        return _ltl_property("ltl_reward", path, source, base, tokens)
    if tok.kind == "id" and tok.text == "C":
        parser.pos += 1
        steps = _bound(parser, constants, source)
        if steps is None:
            raise PropertyError(f"{source!r}: C needs a step bound (C<=k)")
        _finish(parser)
        return Property(kind="cumulative", steps=steps, **base)
    raise PropertyError(
        f"cannot parse the reward path formula {path!r} of {source!r}: expected F phi (reachability reward), C<=k, "
        "or co-safe LTL over quoted labels"
    )


def _ltl_property(kind: str, path: str, source: str, base: dict, tokens: list[Token]) -> Property:
    """An LTL query, its path formula read with PRISM's precedence (checked to parse here); state-formula
    atoms become labels (:attr:`Property.atoms`)."""
    from .errors import LTLError
    from .ltl import parse

    ltl, atoms = (path, ()) if _is_ltl(path) else _atoms_as_labels(tokens, source)
    try:
        parse(ltl, cosafe=False, precedence="prism")  # co-safety is the product's to check
    except LTLError as exc:
        raise PropertyError(f"property {source!r}: {exc}") from None
    return Property(kind=kind, **base, atoms=atoms, ltl=None if ltl == path else ltl)


#: Names of the labels that stand for state-formula atoms in :attr:`Property.ltl`: ``__atom0``, ``__atom1``, ...
ATOM_PREFIX = "__atom"
#: Temporal operators of PRISM's LTL: unary, binary (each optionally step-bounded).
_UNARY_TEMPORAL = ("F", "G", "X")
_BINARY_TEMPORAL = ("U", "W", "R", "M")
_CONNECTIVES = ("&", "|", "=>", "<=>")


def _atoms_as_labels(tokens: list[Token], source: str) -> tuple[str, tuple[tuple[str, StateFormula], ...]] | None:
    """The LTL path formula of ``tokens`` (ending with an ``end`` token) with every atom that is a state
    formula other than a quoted label (``s>=2``, ``(x=1 | y<3)``) written as a label ``"__atom<i>"``
    (:data:`ATOM_PREFIX`), and the (label, formula) pairs; ``None`` if the tokens do not read as such a
    formula, or it has no such atom or no temporal operator (``S`` of a steady-state reward is no atom)."""
    out: list[str] = []
    atoms: dict[str, StateFormula] = {}
    pos, depth, operand, temporal = 0, 0, True, False

    def bound(i: int) -> int:
        if tokens[i].kind == "op" and tokens[i].text in ("<=", "<", ">=", ">"):
            parser = ExpressionParser(tokens, source, i + 1)
            try:
                parser.expression(relations=False)
            except PropertyError:
                return i
            return parser.pos
        return i

    def text(i: int, j: int) -> str:
        return source[tokens[i].pos : tokens[j - 1].pos + len(tokens[j - 1].text) + (2 if tokens[j - 1].kind == "label" else 0)]

    while tokens[pos].kind != "end":
        tok = tokens[pos]
        if operand:
            if tok.kind == "op" and tok.text == "!":
                out.append("!")
                pos += 1
                continue
            if tok.kind == "id" and tok.text in _UNARY_TEMPORAL:
                end = bound(pos + 1)
                out.append(text(pos, end))
                pos, temporal = end, True
                continue
            if tok.kind == "label" or (tok.kind == "id" and tok.text in ("true", "false")):
                out.append(text(pos, pos + 1))
                pos, operand = pos + 1, False
                continue
            parser = ExpressionParser(tokens, source, pos)
            try:
                ast = parser.expression() if tok.kind == "op" and tok.text == "(" else parser._relation()
                follows = parser.peek
                ok = follows.kind == "end" or (follows.kind == "op" and follows.text in (*_CONNECTIVES, ")")) or (
                    follows.kind == "id" and follows.text in _BINARY_TEMPORAL)
            except PropertyError:
                ok = False
            name = text(pos, parser.pos).strip() if ok else ""
            if ok and '"' in name:  # labels inside: read the parentheses as the formula's own
                ok = False
            if ok:
                label = next((k for k, f in atoms.items() if f.text == name), f"{ATOM_PREFIX}{len(atoms)}")
                atoms[label] = StateFormula(name, ast)
                out.append(f'"{label}"')
                pos, operand = parser.pos, False
                continue
            if tok.kind == "op" and tok.text == "(":
                out.append("(")
                pos, depth = pos + 1, depth + 1
                continue
            return None
        if tok.kind == "op" and tok.text in _CONNECTIVES:
            out.append(tok.text)
            pos, operand = pos + 1, True
        elif tok.kind == "id" and tok.text in _BINARY_TEMPORAL:
            end = bound(pos + 1)
            out.append(text(pos, end))
            pos, operand, temporal = end, True, True
        elif tok.kind == "op" and tok.text == ")" and depth > 0:
            out.append(")")
            pos, depth = pos + 1, depth - 1
        else:
            return None
    if operand or depth or not atoms or not temporal:
        return None
    return " ".join(out), tuple(atoms.items())


def _is_ltl(path: str) -> bool:
    return _LTL.fullmatch(path) is not None and '"' in path


def _name(formula: StateFormula) -> str:
    return formula.label if formula.label is not None else formula.text
