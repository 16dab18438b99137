"""Co-safe LTL: parsing (:func:`parse`) and the minimal DFA of good prefixes (:func:`to_dfa`).

>>> dfa = to_dfa("(!p9 U (p1 | p3)) & F p9")
>>> dfa.num_states, dfa.initial, sorted(dfa.accepting), dfa.propositions
(4, 0, [3], ('p1', 'p3', 'p9'))
>>> dfa.step(0, frozenset({"p1"}))
2
>>> [(str(guard), target) for guard, target in dfa.transitions[2]]
[('!p9', 2), ('p9', 3)]
"""

from __future__ import annotations

from .ast import Formula
from .dfa import DFA, to_dfa
from .nnf import normalise
from .parser import parse
from .prism import precedence_warning, prism_ambiguity

__all__ = ["parse", "to_dfa", "normalise", "prism_ambiguity", "precedence_warning", "Formula", "DFA"]
