"""The interval MDP over entry states, its labels and action names.

The intervals themselves come from :mod:`.entry` (``[min, max]`` of landing probabilities over the
chain's nodes of each state); each node's distribution sums to 1, so ``sum lo <= 1 <= sum hi`` holds
by construction; successors no node reaches are left out and zero lower bounds stay exactly zero.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..imdp import IMDP

if TYPE_CHECKING:
    from ..triangulation import Triangulation
    from .model import EntryStates

__all__ = ["FAILURE_LABEL", "UNRESOLVED_LABEL", "ABSORB_ACTION", "IDLE_ACTION", "action_name", "assemble_imdp"]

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


def assemble_imdp(
    tri: "Triangulation",
    choice_targets: list[list[int]],
    states: "EntryStates",
    intervals: list[list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]]],
    start_intervals: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    start_triangle: int,
) -> IMDP:
    """The interval MDP over the entry states (in their order), then the start state, the failure
    state and the unresolved state (both absorbing).

    ``choice_targets[q]`` lists the local target edges of triangle ``q`` (empty: the ``idle`` action),
    ``intervals[q][i][j]`` the (successors, lo, hi) of the j-th choice of the i-th entry state of ``q``,
    ``start_intervals[j]`` those of the start state (in the triangle ``start_triangle``).
    """
    count = len(states.triangle)
    failure = count + 1
    names: dict[str, int] = {}
    choice_offsets, branch_offsets = [0], [0]
    successors, lower, upper, actions = [], [], [], []

    def add(name: str, succ: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        actions.append(names.setdefault(name, len(names)))
        successors.append(succ)
        lower.append(lo)
        upper.append(hi)
        branch_offsets.append(branch_offsets[-1] + len(succ))

    one = np.ones(1)

    def add_state(q: int, rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        if not choice_targets[q]:
            add(IDLE_ACTION, np.array([failure]), one, one)
        for edge, interval in zip(choice_targets[q], rows):
            add(action_name(int(tri.neighbors[q, edge])), *interval)
        choice_offsets.append(len(actions))

    position = np.zeros(tri.num_triangles, dtype=np.int64)
    for s in range(count):
        q = int(states.triangle[s])
        add_state(q, intervals[q][position[q]])
        position[q] += 1
    add_state(start_triangle, start_intervals)
    for _ in range(2):
        add(ABSORB_ACTION, np.array([failure + _]), one, one)
        choice_offsets.append(len(actions))

    owner = np.append(states.triangle, [start_triangle])
    labels = {name: np.concatenate([tri.region[owner] == i, [False, False]]) for i, name in enumerate(tri.region_names)}
    labels[FAILURE_LABEL] = np.concatenate([np.zeros(count + 1, dtype=bool), [True, False]])
    labels[UNRESOLVED_LABEL] = np.concatenate([np.zeros(count + 2, dtype=bool), [True]])
    return IMDP(
        choice_offsets=np.array(choice_offsets),
        branch_offsets=np.array(branch_offsets),
        successors=np.concatenate(successors),
        lower=np.concatenate(lower),
        upper=np.concatenate(upper),
        action_names=tuple(names),
        choice_actions=np.array(actions),
        labels=labels,
        initial=count,
    )
