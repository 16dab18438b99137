"""The product of a labelled interval MDP with the DFA of a co-safe LTL formula.

Semantics (the product reads the label of the state being *entered*):

* product states are pairs ``(s, z)`` of a model state and a DFA state; only the pairs reachable from
  the initial product state are built;
* the initial product state is ``(s0, delta(z0, L(s0)))``: the label of the initial state is read;
* a model transition ``s -> s'`` with interval ``[l, u]`` becomes ``(s, z) -> (s', delta(z, L(s')))``
  with the same interval, and the choices of ``(s, z)`` are those of ``s`` in the same order, so a
  local choice index means the same action in the model and in the product;
* *accepting* product states (accepting ``z``) are absorbing: one choice, action :data:`ACCEPT_ACTION`,
  a ``[1, 1]`` self-loop; they carry the label ``accept``;
* *rejecting* product states (``z`` from which no accepting DFA state is reachable with the letters the
  model's states produce) are absorbing too (action :data:`REJECT_ACTION`): nothing done there can
  reach ``accept``, so their probability of acceptance is 0 either way, and not expanding them keeps
  the product small.

The probability of satisfying the formula from the model's initial state is therefore the probability
of reaching ``accept`` from the product's initial state. Labels of the model are lifted to the product
(``label[s]`` for ``(s, z)``), except that a model label named ``accept`` is replaced by the product's
and PRISM's built-in ``init`` marks the initial product state only. State valuations are lifted the
same way; reward structures are not carried over.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Mapping, Protocol

import numpy as np
import scipy.sparse as sp

from .errors import PropertyError
from .imdp import IMDP
from .ragged import ranges
from .region_automaton import dead_states

__all__ = ["Product", "build_product", "product_for_formula", "ACCEPT_ACTION", "REJECT_ACTION", "ACCEPT_LABEL"]

#: Action name of the self-loop of accepting product states.
ACCEPT_ACTION = "accept"
#: Action name of the self-loop of rejecting product states.
REJECT_ACTION = "reject"
#: Label of the accepting product states.
ACCEPT_LABEL = "accept"


class DFALike(Protocol):
    """What the product needs of a DFA (as produced by :func:`bmdp_mc.ltl.to_dfa`)."""

    num_states: int
    initial: int
    accepting: frozenset[int] | set[int]
    propositions: tuple[str, ...]

    def table(self, valuations: np.ndarray) -> np.ndarray:
        """(num_states, k) successor of every DFA state under each of k valuations."""


@dataclass(frozen=True, eq=False)
class Product:
    """A product interval MDP together with the map back to (model state, DFA state).

    Attributes
    ----------
    imdp : the product as an :class:`~bmdp_mc.imdp.IMDP`, with label ``accept`` and the model's labels.
    model_state, dfa_state : (n_p,) int arrays, the pair ``(s, z)`` of every product state; product
        states are numbered in increasing ``(s, z)`` order.
    absorbing : (n_p,) bool mask of the accepting and rejecting product states (single self-loop).
    dfa : the DFA the product was built with.
    model : the model the product was built from.
    """

    imdp: IMDP
    model_state: np.ndarray
    dfa_state: np.ndarray
    absorbing: np.ndarray
    dfa: DFALike
    model: IMDP

    @property
    def num_states(self) -> int:
        """Number of product states."""
        return self.imdp.num_states

    @property
    def initial(self) -> int:
        """The initial product state."""
        return self.imdp.initial

    @property
    def accepting(self) -> np.ndarray:
        """(n_p,) bool mask of the accepting product states (the label ``accept``)."""
        return self.imdp.labels[ACCEPT_LABEL]

    @cached_property
    def _keys(self) -> np.ndarray:
        return self.model_state * int(self.dfa.num_states) + self.dfa_state  # ascending

    def index(self, s, z):
        """The product state of ``(s, z)``, or -1 where that pair was not built (scalars or arrays)."""
        want = np.asarray(s, dtype=np.int64) * int(self.dfa.num_states) + np.asarray(z, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self._keys, want), len(self._keys) - 1)
        found = np.where(self._keys[pos] == want, pos, -1)
        return int(found) if found.ndim == 0 else found

    def policy_table(self, policy: np.ndarray) -> dict[tuple[int, int], str]:
        """Map a product policy (local choice index per product state) to ``{(s, z): action name}``.

        The DFA state ``z`` is the policy's memory. Absorbing product states (accepting or rejecting)
        are left out, since nothing done there changes the outcome, and so are entries below 0.
        """
        policy = np.asarray(policy, dtype=np.int64)
        if policy.shape != (self.num_states,):
            raise ValueError(f"policy has shape {policy.shape}, expected ({self.num_states},)")
        keep = np.flatnonzero(~self.absorbing & (policy >= 0))
        choices = self.imdp.choice_offsets[keep] + policy[keep]
        names = np.asarray(self.imdp.action_names, dtype=object)[self.imdp.choice_actions[choices]]
        return dict(zip(zip(self.model_state[keep].tolist(), self.dfa_state[keep].tolist()), names.tolist()))


def product_for_formula(model: IMDP, formula) -> Product:
    """The product of ``model`` with the minimal DFA of a co-safe LTL formula (text or parsed formula).

    Every proposition of the formula must be a label of the model (else :class:`PropertyError`).
    """
    from .ltl import to_dfa

    return build_product(model, to_dfa(formula))


def build_product(model: IMDP, dfa: DFALike, *, label_map: Mapping[str, str] | None = None) -> Product:
    """The reachable product of ``model`` with ``dfa`` (see the module docstring for its semantics).

    Parameters
    ----------
    model : a labelled interval MDP.
    dfa : a DFA over the propositions ``dfa.propositions``.
    label_map : proposition -> model label name, for propositions named differently from the labels;
        by default a proposition ``p`` is the model label ``p``.

    Notes
    -----
    Cost: array operations linear in the product's transitions plus a few numpy calls per breadth-first
    layer (a 10^5-state chain, 10^5 layers, takes ~3 s; a random 10^5-state model ~1 s), and a map of
    5 bytes per pair ``(s, z)`` of the full product.
    """
    Z = int(dfa.num_states)
    letter, valuations = _letters(model, dfa, label_map)
    table = np.asarray(dfa.table(valuations), dtype=np.int64)  # (Z, k): DFA successor per letter
    accepting = np.zeros(Z, dtype=bool)
    accepting[sorted(dfa.accepting)] = True
    stop = accepting | dead_states(table, accepting)
    start = model.initial * Z + int(table[dfa.initial, letter[model.initial]])
    keys, key_map = _reachable_keys(model, letter, table, stop, start, Z)
    ms, zs = keys // Z, keys % Z
    imdp = _product_imdp(model, letter, table, keys, key_map, accepting[zs], stop[zs], int(key_map[start]))
    return Product(imdp=imdp, model_state=ms, dfa_state=zs, absorbing=stop[zs], dfa=dfa, model=model)


# ---------------------------------------------------------------------------------------- helpers
def _letters(model: IMDP, dfa: DFALike, label_map: Mapping[str, str] | None) -> tuple[np.ndarray, np.ndarray]:
    """(n,) letter index per model state and the (k, |AP|) bool valuations of those letters."""
    props = tuple(dfa.propositions)
    label_map = label_map or {}
    names = [label_map.get(p, p) for p in props]
    missing = [name for name in names if name not in model.labels]
    if missing:
        known = ", ".join(sorted(model.labels)) or "none"
        raise PropertyError(f"formula uses label {missing[0]!r} which the model does not have; its labels are: {known}")
    n = model.num_states
    codes = np.zeros(n, dtype=np.int64)
    for j, name in enumerate(names):  # one bit per proposition
        if j and j % 30 == 0:  # renumber densely (codes < n) so that 30 more bits fit in int64
            codes = np.unique(codes, return_inverse=True)[1].reshape(n)
        codes = 2 * codes + model.labels[name]
    _, first, letter = np.unique(codes, return_index=True, return_inverse=True)
    valuations = np.array([model.labels[name][first] for name in names], dtype=bool).reshape(len(names), len(first))
    return letter.astype(np.int64).reshape(n), valuations.T


def _reachable_keys(
    model: IMDP, letter: np.ndarray, table: np.ndarray, stop: np.ndarray, start: int, Z: int
) -> tuple[np.ndarray, np.ndarray]:
    """Keys ``s * Z + z`` of the product states reachable from ``start`` (sorted), and the dense map
    key -> product state (defined on those keys only).

    Breadth first, one frontier at a time; states whose DFA state is in ``stop`` are reached but not
    expanded.
    """
    n = model.num_states
    src = model.choice_state[model.branch_choice]
    graph = sp.csr_matrix((np.ones(src.size, dtype=np.int8), (src, model.successors)), shape=(n, n))
    indptr, indices = graph.indptr.astype(np.int64), graph.indices.astype(np.int64)
    seen = np.zeros(n * Z, dtype=bool)
    slot = np.empty(n * Z, dtype=np.int32 if n * Z < 2**31 else np.int64)  # scratch, then the key map
    seen[start] = True
    frontier = np.array([start], dtype=np.int64)
    while frontier.size:
        frontier = frontier[~stop[frontier % Z]]
        s, z = frontier // Z, frontier % Z
        begin = indptr[s]
        counts = indptr[s + 1] - begin
        succ = indices[ranges(begin, counts)]
        keys = succ * Z + table[np.repeat(z, counts), letter[succ]]
        keys = keys[~seen[keys]]
        order = np.arange(keys.size, dtype=slot.dtype)
        slot[keys] = order  # duplicates: one write wins, and keeps the key once
        frontier = keys[slot[keys] == order]
        seen[frontier] = True
    keys = np.flatnonzero(seen)
    slot[keys] = np.arange(keys.size, dtype=slot.dtype)
    return keys, slot


def _product_imdp(
    model: IMDP,
    letter: np.ndarray,
    table: np.ndarray,
    keys: np.ndarray,
    key_map: np.ndarray,
    accepting: np.ndarray,
    stop: np.ndarray,
    initial: int,
) -> IMDP:
    """The product IMDP on the reachable ``keys`` (``key_map``: key -> product state); ``accepting`` and
    ``stop`` are per product state."""
    Z, k = table.shape
    ms, zs = keys // Z, keys % Z
    # choices: those of the model state, in order, or one self-loop for absorbing states
    n_choices = np.where(stop, 1, np.diff(model.choice_offsets)[ms])
    model_choice = ranges(model.choice_offsets[ms], n_choices)
    loop = np.repeat(stop, n_choices)
    # branches: those of the model choice, or the self-loop (patched below)
    n_branches = np.where(loop, 1, np.diff(model.branch_offsets)[model_choice])
    branch_offsets = np.concatenate([[0], np.cumsum(n_branches)])
    model_branch = ranges(model.branch_offsets[model_choice], n_branches)
    succ = model.successors[model_branch]
    z_next = table.ravel()[np.repeat(np.repeat(zs * k, n_choices), n_branches) + letter[succ]]
    successors = key_map[succ * Z + z_next].astype(np.int64)
    lower, upper = model.lower[model_branch], model.upper[model_branch]
    loop_branch = branch_offsets[:-1][loop]
    successors[loop_branch] = np.flatnonzero(stop)
    lower[loop_branch] = upper[loop_branch] = 1.0

    names = list(model.action_names)
    for special, used in ((ACCEPT_ACTION, accepting.any()), (REJECT_ACTION, (stop & ~accepting).any())):
        if used and special not in names:
            names.append(special)
    absorbing_action = np.where(accepting, _index_or(names, ACCEPT_ACTION), _index_or(names, REJECT_ACTION))
    actions = np.where(loop, np.repeat(absorbing_action, n_choices), model.choice_actions[model_choice])
    labels = {name: mask[ms] for name, mask in model.labels.items()}
    labels[ACCEPT_LABEL] = accepting
    if "init" in labels:  # PRISM's built-in label: the initial state, of the product here
        labels["init"] = np.arange(len(keys)) == initial
    return IMDP(
        choice_offsets=np.concatenate([[0], np.cumsum(n_choices)]),
        branch_offsets=branch_offsets,
        successors=successors,
        lower=lower,
        upper=upper,
        action_names=tuple(names),
        choice_actions=actions,
        labels=labels,
        initial=initial,
        state_values={name: values[ms] for name, values in model.state_values.items()},
    )


def _index_or(names: list[str], name: str) -> int:
    """Position of ``name`` in ``names``, or -1."""
    return names.index(name) if name in names else -1
