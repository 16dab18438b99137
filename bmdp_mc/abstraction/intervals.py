"""The interval MDP over entry states, its labels and action names.

The intervals themselves come from :mod:`.entry` (``[min, max]`` of landing probabilities over the
chain's nodes of each state); each node's distribution sums to 1, so ``sum lo <= 1 <= sum hi`` holds
by construction; successors no node reaches are left out and zero lower bounds stay exactly zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable

import numpy as np

from ..imdp import IMDP
from ..ragged import ranges

if TYPE_CHECKING:
    from ..triangulation import Triangulation
    from .model import EntryStates

__all__ = ["FAILURE_LABEL", "UNRESOLVED_LABEL", "ABSORB_ACTION", "IDLE_ACTION", "action_name", "Rows", "assemble_imdp"]

#: Label of the absorbing failure state.
FAILURE_LABEL = "failure"
#: Label of the absorbing unresolved state (a corner-zone hand-over the abstraction does not follow):
#: lower bounds count it as failure, upper bounds as acceptance.
UNRESOLVED_LABEL = "unresolved"
#: The failure state's only action (a self-loop).
ABSORB_ACTION = "absorb"
#: The only action of a triangle without a free neighbour: it ends in failure with probability 1.
IDLE_ACTION = "idle"

def action_name(target: int) -> str:
    """Name of the action aiming at neighbour triangle ``target``: ``go<target>``."""
    return f"go{target}"


@dataclass(frozen=True, eq=False)
class Rows:
    """The intervals of a sequence of choices, flat: choice ``i`` has ``lengths[i]`` branches, the next ones
    of ``successors``, ``lower`` and ``upper``. Workers return their triangles' intervals in this form (a
    few arrays per triangle, not three per choice)."""

    lengths: np.ndarray
    successors: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def pack(cls, rows: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> "Rows":
        """The rows ``(successors, lo, hi)`` of the choices, in order."""
        rows = list(rows)
        if not rows:
            return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
        succ, lo, hi = zip(*rows)
        return cls(np.array([len(x) for x in succ], dtype=np.int64), np.concatenate(succ), np.concatenate(lo),
                   np.concatenate(hi))

    @classmethod
    def join(cls, blocks: list["Rows | None"]) -> "Rows":
        """The choices of ``blocks``, one block after the other. Empties the list as it copies (each entry
        set to None), so that a block's memory is given back once it is copied, where nothing else holds it."""
        sizes = [(len(b.lengths), len(b.successors)) for b in blocks]
        choices, branches = (sum(x) for x in zip(*sizes)) if sizes else (0, 0)
        out = cls(np.empty(choices, dtype=np.int64), np.empty(branches, dtype=np.int64), np.empty(branches),
                  np.empty(branches))
        c = b = 0
        for i, (dc, db) in enumerate(sizes):
            block, blocks[i] = blocks[i], None
            out.lengths[c: c + dc] = block.lengths
            out.successors[b: b + db] = block.successors
            out.lower[b: b + db] = block.lower
            out.upper[b: b + db] = block.upper
            c, b = c + dc, b + db
        return out

    @property
    def num_choices(self) -> int:
        return len(self.lengths)


def assemble_imdp(
    tri: "Triangulation",
    choice_targets: list[list[int]],
    states: "EntryStates",
    intervals: list[Rows],
    start_intervals: Rows,
    start_triangle: int,
) -> IMDP:
    """The interval MDP over the entry states (in their order), then the start state, the failure
    state and the unresolved state (both absorbing).

    ``choice_targets[q]`` lists the local target edges of triangle ``q`` (empty: the ``idle`` action),
    ``intervals[q]`` the rows of the choices of the entry states of ``q`` (state by state, in their order,
    each state's in the order of ``choice_targets[q]``; the list is emptied, so that each block's memory is
    given back once it is copied), ``start_intervals`` those of the start state (in the triangle
    ``start_triangle``; not read for the ``idle`` action). The entry states are numbered triangle after
    triangle (as :func:`~.build.entry_states` numbers them). Action indices are numbered by first
    appearance along the choices.
    """
    count = len(states.triangle)
    failure = count + 1
    k = np.array([len(t) for t in choice_targets], dtype=np.int64)
    owner = np.asarray(states.triangle, dtype=np.int64)
    if np.any(np.diff(owner) < 0) or np.any(k[owner] == 0):
        raise ValueError("entry states must be numbered triangle after triangle, on edges with a neighbour")
    if sum(r.num_choices for r in intervals) != int(k[owner].sum()):
        raise ValueError("the intervals do not have one row per entry state and target edge")
    idle = k[start_triangle] == 0
    one = np.ones(1)
    start = Rows(np.ones(1, dtype=np.int64), np.array([failure]), one, one) if idle else start_intervals
    absorb = Rows(np.ones(2, dtype=np.int64), np.array([failure, failure + 1]), np.ones(2), np.ones(2))
    blocks = intervals + [start, absorb]
    intervals.clear()  # the blocks are now held by ``blocks`` only, which the join empties
    rows = Rows.join(blocks)

    # action per choice: the neighbour aimed at (>= 0), idle (-1), absorb (-2)
    aims = [tri.neighbors[q, t].astype(np.int64) for q, t in enumerate(choice_targets)]
    flat = np.concatenate(aims) if aims else np.zeros(0, dtype=np.int64)
    aim_start = np.concatenate([[0], np.cumsum(k)])[:-1]
    keys = np.concatenate([flat[ranges(aim_start[owner], k[owner])],
                           [-1] if idle else aims[start_triangle],
                           [-2, -2]])
    unique, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    appearance = np.argsort(first, kind="stable")
    number = np.empty(len(unique), dtype=np.int64)
    number[appearance] = np.arange(len(unique))
    special = {-1: IDLE_ACTION, -2: ABSORB_ACTION}
    names = tuple(special.get(int(key), action_name(int(key))) for key in unique[appearance])

    choice_counts = np.concatenate([k[owner], [1 if idle else k[start_triangle]], [1, 1]])
    state_owner = np.append(owner, [start_triangle])
    labels = {name: np.concatenate([tri.region[state_owner] == i, [False, False]]) for i, name in enumerate(tri.region_names)}
    labels[FAILURE_LABEL] = np.concatenate([np.zeros(count + 1, dtype=bool), [True, False]])
    labels[UNRESOLVED_LABEL] = np.concatenate([np.zeros(count + 2, dtype=bool), [True]])
    return IMDP(
        choice_offsets=np.concatenate([[0], np.cumsum(choice_counts)]),
        branch_offsets=np.concatenate([[0], np.cumsum(rows.lengths)]),
        successors=rows.successors,
        lower=rows.lower,
        upper=rows.upper,
        action_names=names,
        choice_actions=number[inverse.ravel()],
        labels=labels,
        initial=count,
    )
