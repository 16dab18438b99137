"""The start state of an abstraction for another start point than the workspace's."""

from __future__ import annotations

import numpy as np

from ..errors import BmdpError
from ..imdp import IMDP
from .build import point_rows
from .intervals import IDLE_ACTION
from .model import Abstraction

__all__ = ["start_model", "point_intervals"]


def point_intervals(abstraction: Abstraction, q: int, action: int, point: np.ndarray) -> dict[int, tuple[float, float]]:
    """``{successor state: (lo, hi)}`` of a start state at ``point`` in ``q`` under the action aiming at
    ``action``: the [min, max] of the landing distribution over the chain's nodes within
    :attr:`~.model.Abstraction.start_radius` lattice spacings (and the immediate exits within a fine
    spacing, :func:`~.entry.point_limits`)."""
    succ, lo, hi = _point_rows(abstraction, q, action, np.asarray(point, dtype=float))
    return {int(s): (float(a), float(b)) for s, a, b in zip(succ, lo, hi)}


def _point_rows(a: Abstraction, q: int, action: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(successors, lo, hi) of a start state at ``point`` in ``q``, as the build computes them."""
    return point_rows([a.landing(q, action)], a.geometry(q), a.workspace.free, point, float(a.options["h"]), a.failure,
                      a.unresolved, a.start_radius)[0]


def start_model(abstraction: Abstraction, point: tuple[float, float]) -> IMDP:
    """The abstraction's interval MDP with the start state's choices computed for ``point`` (in the
    free space): per action the [min, max] of the landing distribution over the fine nodes near it."""
    A, m = abstraction, abstraction.imdp
    x = np.asarray(point, dtype=float)
    q = int(A.locate(x[None])[0])
    if q < 0:
        raise BmdpError(f"start point ({x[0]:g}, {x[1]:g}) lies outside the free space")
    rows = []
    for action in A.actions(q):
        rows.append(_point_rows(A, q, action, x))
    s = A.start_state
    c0, c1 = int(m.choice_offsets[s]), int(m.choice_offsets[s + 1])
    b0, b1 = int(m.branch_offsets[c0]), int(m.branch_offsets[c1])
    names = list(m.action_names)
    if rows:
        actions, succ, lo, hi = [], [], [], []
        for (sc, l, u), target in zip(rows, A.actions(q)):
            name = f"go{target}"
            if name not in names:
                names.append(name)
            actions.append(names.index(name))
            succ.append(sc)
            lo.append(l)
            hi.append(u)
    else:
        if IDLE_ACTION not in names:
            names.append(IDLE_ACTION)
        actions, succ, lo, hi = [names.index(IDLE_ACTION)], [np.array([A.failure])], [np.ones(1)], [np.ones(1)]
    counts = np.array([len(v) for v in succ])
    branch_offsets = np.concatenate([
        m.branch_offsets[: c0 + 1],
        b0 + np.cumsum(counts),
        m.branch_offsets[c1 + 1:] - (b1 - b0) + int(counts.sum()),
    ])
    choice_offsets = np.concatenate([m.choice_offsets[: s + 1], m.choice_offsets[s + 1:] - (c1 - c0) + len(actions)])
    labels = dict(m.labels)
    for name, mask in labels.items():
        if name in A.triangulation.region_names:
            mask = mask.copy()
            mask[s] = A.triangulation.region[q] == A.triangulation.region_names.index(name)
            labels[name] = mask
    return IMDP(
        choice_offsets=choice_offsets,
        branch_offsets=branch_offsets,
        successors=np.concatenate([m.successors[:b0], *succ, m.successors[b1:]]),
        lower=np.concatenate([m.lower[:b0], *lo, m.lower[b1:]]),
        upper=np.concatenate([m.upper[:b0], *hi, m.upper[b1:]]),
        action_names=tuple(names),
        choice_actions=np.concatenate([m.choice_actions[:c0], actions, m.choice_actions[c1:]]).astype(np.int64),
        labels=labels,
        initial=s,
    )
