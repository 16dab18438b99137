"""The minimal complete DFA of the good prefixes of a co-safe LTL formula.

States are ``0 .. num_states - 1`` (numbered breadth-first from the initial state).  A finite word is
accepted when every infinite continuation of it satisfies the formula; accepting states are absorbing,
and there is at most one accepting state and at most one rejecting sink.

Letters are sets of the propositions that hold.  For many letters at once (the product with a
labelled model), :meth:`DFA.table` maps a Boolean matrix of valuations to successors in one call.
"""

from __future__ import annotations

import contextlib
import functools
import heapq
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from .ast import Formula
from .guards import Guards
from .minimise import minimise, relabel
from .nnf import normalise
from .parser import parse
from .progression import Automaton, explore

__all__ = ["DFA", "to_dfa", "DEFAULT_MAX_STATES"]


#: Default limit on a DFA's states (:func:`to_dfa`, ``bmdp-mc dfa --max-dfa-states``).
DEFAULT_MAX_STATES = 100_000


@dataclass(frozen=True, eq=False)
class DFA:
    """A complete deterministic automaton over letters ``frozenset[str]`` of true propositions.

    Attributes
    ----------
    propositions
        Sorted proposition names; the columns of :meth:`table` valuations follow this order.
    initial
        The initial state.
    accepting
        The accepting (absorbing) states.
    """

    propositions: tuple[str, ...]
    initial: int
    accepting: frozenset[int]
    #: Per state, the root of its successor diagram in ``_nodes`` (see :class:`minimise.Diagrams`).
    _roots: tuple[int, ...] = field(repr=False)
    _nodes: tuple[tuple[int, int, int], ...] = field(repr=False)

    @property
    def num_states(self) -> int:
        """Number of states, the rejecting sink included."""
        return len(self._roots)

    @functools.cached_property
    def transitions(self) -> tuple[tuple[tuple[Formula, int], ...], ...]:
        """Per state, its ``(guard, successor)`` pairs, one per successor, in successor order.

        The guards are propositional formulas over :attr:`propositions` that partition the letters;
        ``str(guard)`` is input syntax, e.g. ``p1 & !p9``.  Computed on first use.
        """
        guards = Guards(self._nodes, self.propositions)
        with _recursion_headroom(len(self.propositions)):
            return tuple(tuple(guards.of_state(root)) for root in self._roots)

    @functools.cached_property
    def rejecting_sink(self) -> int | None:
        """The state from which no word is accepted, if there is one."""
        predecessors: list[set[int]] = [set() for _ in self._roots]
        for state, root in enumerate(self._roots):
            for target in _leaves(self._nodes, root):
                predecessors[target].add(state)
        alive, work = set(self.accepting), list(self.accepting)
        while work:
            for state in predecessors[work.pop()] - alive:
                alive.add(state)
                work.append(state)
        dead = [s for s in range(self.num_states) if s not in alive]
        return dead[0] if dead else None

    def step(self, state: int, letter: Iterable[str]) -> int:
        """The successor of ``state`` on the letter in which exactly the names in ``letter`` hold.

        Names that are not among :attr:`propositions` are ignored.
        """
        if isinstance(letter, str):
            raise TypeError(f"a letter is a set of proposition names, not the string {letter!r}")
        letter = letter if isinstance(letter, (set, frozenset)) else frozenset(letter)
        ref = self._roots[state]
        nodes, names = self._nodes, self.propositions
        while ref >= 0:
            v, lo, hi = nodes[ref]
            ref = hi if names[v] in letter else lo
        return -1 - ref

    def run(self, word: Iterable[Iterable[str]], *, start: int | None = None) -> int:
        """The state reached from ``start`` (default: the initial state) after reading ``word``."""
        state = self.initial if start is None else start
        for letter in word:
            state = self.step(state, letter)
        return state

    def accepts(self, word: Iterable[Iterable[str]]) -> bool:
        """Is ``word`` a good prefix (does it lead to an accepting state)?"""
        return self.run(word) in self.accepting

    def table(self, valuations: np.ndarray) -> np.ndarray:
        """Successors of every state on each of ``k`` letters given as valuations.

        Parameters
        ----------
        valuations
            Boolean array of shape ``(k, len(propositions))``; row ``i`` says which propositions hold
            in letter ``i`` (columns in :attr:`propositions` order).

        Returns
        -------
        numpy.ndarray
            Integer array of shape ``(num_states, k)``: entry ``[q, i]`` is the successor of ``q`` on
            letter ``i``.
        """
        values = np.asarray(valuations, dtype=bool)
        if values.ndim != 2 or values.shape[1] != len(self.propositions):
            raise ValueError(f"valuations must have shape (k, {len(self.propositions)}), got {values.shape}")
        distinct, inverse = _distinct_rows(values)
        out = np.empty((self.num_states, len(distinct)), dtype=np.int64)
        for state, root in enumerate(self._roots):
            self._evaluate(root, distinct, out[state])
        return out[:, inverse]

    def _evaluate(self, root: int, values: np.ndarray, out: np.ndarray) -> None:
        """Write the leaf reached from ``root`` for each row of ``values`` into ``out``."""
        rows_at: dict[int, list[np.ndarray]] = {root: [np.arange(len(values))]}
        heap = [(self._nodes[root][0] if root >= 0 else -1, root)]
        while heap:
            _, ref = heapq.heappop(heap)
            rows = np.concatenate(rows_at.pop(ref))
            if ref < 0:
                out[rows] = -1 - ref
                continue
            v, lo, hi = self._nodes[ref]
            holds = values[rows, v]
            for child, part in ((hi, rows[holds]), (lo, rows[~holds])):
                if len(part) == 0:
                    continue
                if child not in rows_at:
                    rows_at[child] = []
                    heapq.heappush(heap, (self._nodes[child][0] if child >= 0 else sys.maxsize, child))
                rows_at[child].append(part)

    def as_dict(self) -> dict:
        """JSON-ready description: states (count), initial, accepting, propositions, transitions."""
        return {
            "states": self.num_states,
            "initial": self.initial,
            "accepting": sorted(self.accepting),
            "propositions": list(self.propositions),
            "transitions": [{"from": s, "to": t, "guard": str(g)}
                            for s, edges in enumerate(self.transitions) for g, t in edges],
        }

    def to_dot(self) -> str:
        """The automaton in Graphviz dot syntax (accepting states double circles)."""
        lines = ["digraph DFA {", "  rankdir=LR;", "  node [shape=circle];",
                 '  init [shape=point, label=""];', f"  init -> {self.initial};"]
        lines += [f"  {s} [shape=doublecircle];" for s in sorted(self.accepting)]
        for s, edges in enumerate(self.transitions):
            for guard, target in edges:
                label = str(guard).replace("\\", "\\\\").replace('"', '\\"')
                lines.append(f'  {s} -> {target} [label="{label}"];')
        lines.append("}")
        return "\n".join(lines) + "\n"


def _distinct_rows(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of a Boolean matrix and, per row, the index of its distinct row."""
    width = values.shape[1]
    if width > 62:
        distinct, inverse = np.unique(values, axis=0, return_inverse=True)
        return distinct, inverse.reshape(-1)
    codes = values.astype(np.int64) @ (np.int64(1) << np.arange(width, dtype=np.int64))
    _, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
    return values[first], inverse.reshape(-1)


def to_dfa(formula: str | Formula, *, max_states: int | None = DEFAULT_MAX_STATES) -> DFA:
    """The minimal complete DFA of good prefixes of a syntactically co-safe LTL formula.

    Parameters
    ----------
    formula
        Formula text (see :func:`bmdp_mc.ltl.parse`) or a parsed :class:`Formula`.  The DFA's
        propositions are all those written in it, even ones that simplification removes.
    max_states
        Limit on the states of the automaton before minimisation (None: no limit).

    Raises
    ------
    LTLSyntaxError
        The text does not parse.
    NotCoSafeError
        The formula is not syntactically co-safe.
    ResourceError
        The automaton has more than ``max_states`` states (raised as soon as they are found).
    """
    tree = formula if isinstance(formula, Formula) else parse(formula)
    with _recursion_headroom(_size(tree)):
        automaton = explore(normalise(tree), tree.propositions, max_states)
        return _assemble(automaton, minimise(automaton))


def _size(formula: Formula) -> int:
    """Number of nodes of a formula tree."""
    count, stack = 0, [formula]
    while stack:
        count += 1
        stack.extend(stack.pop().children)
    return count


@contextlib.contextmanager
def _recursion_headroom(size: int) -> Iterator[None]:
    """Temporarily allow enough nested calls for a formula of ``size`` nodes.

    BDD operations recurse once per variable, and there are at most two variables per node.
    """
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10_000 + 4 * size))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def _assemble(automaton: Automaton, block: list[int]) -> DFA:
    """The quotient automaton, states renumbered breadth-first, with guards."""
    diagrams, roots = relabel(automaton, block)
    representative: dict[int, int] = {}
    for state, b in enumerate(block):
        representative.setdefault(b, state)
    order = [block[0]]
    number = {block[0]: 0}
    i = 0
    while i < len(order):
        for target in _leaves(diagrams.nodes, roots[representative[order[i]]]):
            if target not in number:
                number[target] = len(order)
                order.append(target)
        i += 1
    final_block = [number[b] for b in block]
    diagrams, roots = relabel(automaton, final_block)
    final_roots = tuple(roots[representative[b]] for b in order)
    accepting = frozenset(number[block[s]] for s, acc in enumerate(automaton.accepting) if acc)
    return DFA(automaton.propositions, 0, accepting, final_roots, tuple(diagrams.nodes))


def _leaves(nodes: Sequence[tuple[int, int, int]], root: int) -> list[int]:
    """The leaves of a diagram in depth-first order, low branch first."""
    found: list[int] = []
    stack, seen = [root], set()
    while stack:
        ref = stack.pop()
        if ref in seen:
            continue
        seen.add(ref)
        if ref < 0:
            found.append(-1 - ref)
        else:
            _, lo, hi = nodes[ref]
            stack.extend((hi, lo))
    return found
