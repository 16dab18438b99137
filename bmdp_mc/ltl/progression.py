"""The automaton of a co-safe NNF formula by symbolic formula progression.

A state is a Boolean function over *state variables*: one per proposition (a constraint on the next
letter, left by ``X p``) and one per temporal subformula (``X``, ``F``, ``U``, ``M``).  Its canonical
form is a BDD, so propositionally equivalent residual formulas are one state.  Progressing a state by
a symbolic letter substitutes each state variable by its one-step unfolding, e.g.
``F a  ->  a | F a`` and ``a U b  ->  b | (a & a U b)``, where the propositions of the current letter are
*letter variables* ordered above all state variables.  The part of the result above the state
variables is a decision diagram over the letter whose leaves are the successor states.

A state is accepting when every infinite continuation satisfies it: progression reaches ``true`` on
every path (the co-safe formulas are exactly those whose models all have such a good prefix).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ResourceError
from .ast import And, Const, Finally, Formula, Next, Not, Or, Prop, StrongRelease, Until
from .bdd import BDD

__all__ = ["Automaton", "explore", "TRANSITIONS_PER_STATE"]

#: With a state limit N, exploration also stops beyond this many times N transitions.
TRANSITIONS_PER_STATE = 10


@dataclass
class Automaton:
    """The unminimised automaton: ``roots[s]`` is the successor diagram of state ``s`` (0 is initial).

    The diagram is a BDD whose nodes with ``var < num_letters`` test the letter's propositions (in
    ``propositions`` order); the first node below them is a state's BDD, listed in ``index``.
    """

    bdd: BDD
    propositions: tuple[str, ...]
    states: list[int]
    index: dict[int, int]
    roots: list[int]
    successors: list[list[int]]
    accepting: list[bool]

    @property
    def num_letters(self) -> int:
        """Number of letter variables (= propositions)."""
        return len(self.propositions)


def explore(formula: Formula, propositions: tuple[str, ...], max_states: int | None = None) -> Automaton:
    """The reachable automaton of ``formula`` (in co-safe negation normal form).

    ``propositions`` (sorted, a superset of those of ``formula``) are the letter's propositions. More
    than ``max_states`` reachable states, or more than :data:`TRANSITIONS_PER_STATE` times as many
    transitions (None: no limit), raise :class:`~bmdp_mc.errors.ResourceError` as soon as they are found
    (the work per state grows with its successors: ``F p1 & ... & F p14`` has 16,384 states but
    4,782,969 transitions).
    """
    return _Builder(formula, propositions).run(max_states)


class _Builder:
    def __init__(self, formula: Formula, propositions: tuple[str, ...]) -> None:
        self.formula = formula
        self.propositions = propositions
        self.prop_index = {name: i for i, name in enumerate(self.propositions)}
        self.bdd = BDD()
        self.num_letters = len(self.propositions)
        # state variable of each temporal subformula (by identity: NNF output shares subtrees)
        self.atom_var: dict[Formula, int] = {}
        self.atom_of_var: dict[int, Formula] = {}
        self._number_atoms(formula)
        self._encoded: dict[int, int] = {}
        self._delta: dict[int, int] = {}
        self._compose: dict[int, int] = {0: 0, 1: 1}
        self._frontier: dict[int, frozenset[int]] = {}

    def _number_atoms(self, formula: Formula) -> None:
        """Assign state variables to temporal subformulas in depth-first pre-order."""
        next_var = 2 * self.num_letters
        stack = [formula]
        while stack:
            node = stack.pop()
            if isinstance(node, (Next, Finally, Until, StrongRelease)) and node not in self.atom_var:
                self.atom_var[node] = next_var
                self.atom_of_var[next_var] = node
                next_var += 1
            stack.extend(reversed(node.children))

    def encode(self, f: Formula) -> int:
        """The BDD of ``f`` over state variables."""
        key = id(f)
        found = self._encoded.get(key)
        if found is not None:
            return found
        bdd = self.bdd
        if isinstance(f, Const):
            result = 1 if f.value else 0
        elif isinstance(f, Prop):
            result = bdd.variable(self.num_letters + self.prop_index[f.name])
        elif isinstance(f, Not):  # NNF: negation only on propositions
            result = bdd.variable(self.num_letters + self.prop_index[f.arg.name], positive=False)
        elif isinstance(f, (And, Or)):
            # combine bottom-up in variable order: linear for long chains of literals
            parts = sorted((self.encode(arg) for arg in f.args), key=bdd.var.__getitem__, reverse=True)
            combine = bdd.conj if isinstance(f, And) else bdd.disj
            result = 1 if isinstance(f, And) else 0
            for part in parts:
                result = combine(part, result)
        else:
            result = bdd.variable(self.atom_var[f])
        self._encoded[key] = result
        return result

    def delta(self, v: int) -> int:
        """The one-step unfolding of state variable ``v`` (letter variables on top)."""
        found = self._delta.get(v)
        if found is not None:
            return found
        bdd = self.bdd
        if v < 2 * self.num_letters:
            result = bdd.variable(v - self.num_letters)
        else:
            atom = self.atom_of_var[v]
            here = bdd.variable(v)
            if isinstance(atom, Next):
                result = self.encode(atom.arg)
            elif isinstance(atom, Finally):
                result = bdd.disj(self.progress(self.encode(atom.arg)), here)
            elif isinstance(atom, Until):
                left, right = self.progress(self.encode(atom.left)), self.progress(self.encode(atom.right))
                result = bdd.disj(right, bdd.conj(left, here))
            else:  # StrongRelease: a M b == b & (a | X(a M b))
                left, right = self.progress(self.encode(atom.left)), self.progress(self.encode(atom.right))
                result = bdd.conj(right, bdd.disj(left, here))
        self._delta[v] = result
        return result

    def progress(self, state: int) -> int:
        """The successor diagram of a state BDD: every state variable replaced by its unfolding."""
        memo = self._compose
        found = memo.get(state)
        if found is not None:
            return found
        bdd = self.bdd
        result = bdd.ite(self.delta(bdd.var[state]), self.progress(bdd.hi[state]), self.progress(bdd.lo[state]))
        memo[state] = result
        return result

    def frontier(self, root: int) -> frozenset[int]:
        """The state BDDs at the bottom of the letter part of a successor diagram (memoised)."""
        found = self._frontier.get(root)
        if found is None:
            bdd = self.bdd
            if bdd.var[root] >= self.num_letters:
                found = frozenset((root,))
            else:
                found = self.frontier(bdd.lo[root]) | self.frontier(bdd.hi[root])
            self._frontier[root] = found
        return found

    def run(self, max_states: int | None = None) -> Automaton:
        initial = self.encode(self.formula)
        states, index = [initial], {initial: 0}
        roots: list[int] = []
        successors: list[list[int]] = []
        i = edges = 0
        while i < len(states):
            root = self.progress(states[i])
            roots.append(root)
            succ = []
            for node in sorted(self.frontier(root)):
                if node not in index:
                    if max_states is not None and len(states) >= max_states:
                        raise ResourceError(
                            f"the automaton of this formula has more than {max_states:,} states; raise the "
                            "limit with --max-dfa-states (time and memory grow with it) or split the task"
                        )
                    index[node] = len(states)
                    states.append(node)
                succ.append(index[node])
            successors.append(succ)
            edges += len(succ)
            if max_states is not None and edges > TRANSITIONS_PER_STATE * max_states:
                raise ResourceError(
                    f"the automaton of this formula has more than {TRANSITIONS_PER_STATE * max_states:,} "
                    f"transitions ({TRANSITIONS_PER_STATE} per state allowed); raise the limit with "
                    "--max-dfa-states (time and memory grow with it) or split the task"
                )
            i += 1
        return Automaton(self.bdd, self.propositions, states, index, roots, successors,
                         _universal(states, successors))


def _universal(states: list[int], successors: list[list[int]]) -> list[bool]:
    """Per state: does every infinite path reach the state ``true`` (BDD node 1)?"""
    good = [node == 1 for node in states]
    pending = [len(set(succ)) for succ in successors]
    predecessors: list[list[int]] = [[] for _ in states]
    for s, succ in enumerate(successors):
        for t in set(succ):
            predecessors[t].append(s)
    work = [s for s in range(len(states)) if good[s]]
    while work:
        t = work.pop()
        for s in predecessors[t]:
            if not good[s]:
                pending[s] -= 1
                if pending[s] == 0:
                    good[s] = True
                    work.append(s)
    return good
