"""The DFA of a co-safe LTL task over a workspace's regions, as the planners and the simulator read it.

Letter ``0`` is "no region", letter ``k`` is region ``k - 1`` (regions do not overlap, so every point
has one letter). :func:`region_automaton` translates the spec, checks that its atoms name regions and
tabulates the DFA over these letters with its accepting and rejecting (can no longer accept) states.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
import scipy.sparse as sp

from .errors import PropertyError

if TYPE_CHECKING:
    from .ltl import DFA
    from .planning import HybridPolicy

__all__ = ["RegionAutomaton", "region_automaton", "letter_valuations", "dead_states"]


@dataclass(frozen=True, eq=False)
class RegionAutomaton:
    """A DFA over letter indices: ``table[z, letter]`` successor, ``accepting`` and ``rejecting``
    (cannot accept any more) masks per state."""

    table: np.ndarray
    initial: int
    accepting: np.ndarray
    rejecting: np.ndarray

    @property
    def live(self) -> int:
        """The number of states neither accepting nor rejecting: a product holds at most one copy of the
        model per such state (the others are absorbing)."""
        return int(np.sum(~(self.accepting | self.rejecting)))

    @classmethod
    def from_policy(cls, policy: "HybridPolicy") -> "RegionAutomaton":
        """The DFA of a hybrid policy (letters: 0 = no region, k = region k - 1)."""
        return cls(policy.dfa_table, policy.dfa_initial, policy.accepting, policy.rejecting)


def region_automaton(spec: str, region_names: Sequence[str]) -> tuple["DFA", RegionAutomaton]:
    """The minimal DFA of the co-safe LTL ``spec`` and its table over the letters of ``region_names``;
    raises :class:`~bmdp_mc.errors.PropertyError` when an atom of the spec names no region."""
    from .ltl import to_dfa

    names = tuple(region_names)
    dfa = to_dfa(spec)
    unknown = [p for p in dfa.propositions if p not in names]
    if unknown:
        raise PropertyError(
            f"spec uses atom {unknown[0]!r} which names no region; the regions are: {', '.join(names) or 'none'}"
        )
    table = np.asarray(dfa.table(letter_valuations(names, dfa.propositions)), dtype=np.int64)
    accepting = np.zeros(dfa.num_states, dtype=bool)
    accepting[sorted(dfa.accepting)] = True
    return dfa, RegionAutomaton(table, int(dfa.initial), accepting, dead_states(table, accepting))


def letter_valuations(region_names: Sequence[str], propositions: Sequence[str]) -> np.ndarray:
    """(R + 1, |propositions|) valuations of the letters: row 0 no region, row k region k - 1."""
    names = list(region_names)
    out = np.zeros((len(names) + 1, len(propositions)), dtype=bool)
    for j, p in enumerate(propositions):
        if p in names:
            out[names.index(p) + 1, j] = True
    return out


def dead_states(table: np.ndarray, accepting: np.ndarray) -> np.ndarray:
    """(Z,) DFA states from which no accepting state is reachable through the letters of ``table``."""
    Z, k = table.shape
    step = sp.csr_matrix((np.ones(Z * k), (np.repeat(np.arange(Z), k), table.ravel())), shape=(Z, Z))
    live = accepting.copy()
    for _ in range(Z):
        grown = live | (step @ live.astype(float) > 0)
        if np.array_equal(grown, live):
            break
        live = grown
    return ~live
