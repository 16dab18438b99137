"""Interval transition probabilities from per-state exit distributions, and the interval MDP.

For a choice (triangle q, target) each chain state of q has a distribution over the successors of q
(the neighbour across each edge, the failure state for an edge on the free-space boundary; two
boundary edges merge into failure). The interval of a successor is [min, max] over the states (which
states: :mod:`.boundary`). Each state's distribution sums to 1 up to rounding, so
``sum lo <= 1 <= sum hi`` holds by construction; successors no state can reach (max exactly 0) are
left out and zero lower bounds stay exactly zero.
"""

from __future__ import annotations

import numpy as np

from ..imdp import IMDP

__all__ = ["FAILURE_LABEL", "ABSORB_ACTION", "IDLE_ACTION", "action_name", "successors_of", "merge_exits", "node_intervals", "assemble_imdp"]

#: Label of the absorbing failure state.
FAILURE_LABEL = "failure"
#: The failure state's only action (a self-loop).
ABSORB_ACTION = "absorb"
#: The only action of a triangle without a free neighbour: it ends in failure with probability 1.
IDLE_ACTION = "idle"

#: Largest rounding error accepted in a node's exit distribution before it is called a bug.
_ROUNDING = 1e-9


def action_name(target: int) -> str:
    """Name of the action aiming at neighbour triangle ``target``: ``go<target>``."""
    return f"go{target}"


def successors_of(neighbors: np.ndarray, failure: int) -> np.ndarray:
    """(3,) successor state of each local edge of a triangle: its neighbour, or ``failure``."""
    return np.where(neighbors >= 0, neighbors, failure)


def merge_exits(exits: np.ndarray, edge_successors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge per-edge exit probabilities (..., 3) into sorted distinct successors: (succ (s,), probs (..., s))."""
    succ, inverse = np.unique(edge_successors, return_inverse=True)
    out = np.zeros(exits.shape[:-1] + (len(succ),))
    for e in range(3):
        out[..., inverse[e]] += exits[..., e]
    return succ, out


def node_intervals(exits: np.ndarray, edge_successors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Successors and [lo, hi] over the states of one choice, from their (N, 3) exit probabilities."""
    total = exits.sum(axis=1)
    if np.any(np.abs(total - 1.0) > _ROUNDING):
        worst = float(total[np.argmax(np.abs(total - 1.0))])
        raise ArithmeticError(f"a chain state's exit distribution sums to {worst!r}, not 1")
    succ, probs = merge_exits(np.clip(exits, 0.0, 1.0), edge_successors)
    lo, hi = probs.min(axis=0), probs.max(axis=0)
    keep = hi > 0.0
    return succ[keep], lo[keep], hi[keep]


def assemble_imdp(
    neighbors: np.ndarray,
    choice_targets: list[list[int]],
    choice_intervals: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]],
    region: np.ndarray,
    region_names: tuple[str, ...],
    initial: int,
) -> IMDP:
    """The interval MDP: states are the triangles plus a final failure state.

    ``choice_targets[q]`` lists the local target edges of triangle ``q`` (empty: the ``idle`` action),
    ``choice_intervals[q][j]`` the (successors, lo, hi) of its j-th choice (:func:`node_intervals`).
    """
    n = len(neighbors)
    failure = n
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
    for q in range(n):
        if not choice_targets[q]:
            add(IDLE_ACTION, np.array([failure]), one, one)
        for edge, interval in zip(choice_targets[q], choice_intervals[q]):
            add(action_name(int(neighbors[q, edge])), *interval)
        choice_offsets.append(len(actions))
    add(ABSORB_ACTION, np.array([failure]), one, one)
    choice_offsets.append(len(actions))

    labels = {name: np.append(region == i, False) for i, name in enumerate(region_names)}
    labels[FAILURE_LABEL] = np.append(np.zeros(n, dtype=bool), True)
    return IMDP(
        choice_offsets=np.array(choice_offsets),
        branch_offsets=np.array(branch_offsets),
        successors=np.concatenate(successors),
        lower=np.concatenate(lower),
        upper=np.concatenate(upper),
        action_names=tuple(names),
        choice_actions=np.array(actions),
        labels=labels,
        initial=initial,
    )
