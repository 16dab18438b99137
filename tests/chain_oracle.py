"""An oracle for the abstraction tests: the locally consistent chain itself as a point MDP (every
sampled entry node a state of its own), whose exact value the abstraction's range must contain."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csc_matrix, identity
from scipy.sparse.linalg import splu

from bmdp_mc.abstraction.chain import LATTICE_VECTORS, direction_table, fitted_rates, nearest_in_table, node_table
from bmdp_mc.abstraction.entry import FACTOR, entry_samples, fine_lattice, landing_columns
from bmdp_mc.imdp import IMDP

__all__ = ["chain_point_mdp", "landing_by_point"]


def landing_by_point(a, q, action, rows, entry_points, offsets, failure, unresolved):
    """Rows (len(rows), point states) of the chain's point MDP: the landing distribution of the fine
    nodes ``rows`` of ``q`` where each landing in an entry state goes to that state's entry node
    nearest to the landing point."""
    h = float(a.options["h"])
    geom = a.geometry(q)
    fine = fine_lattice(a.domain(q), a.workspace.free, h=h, directions=8, origin=a.frame["origin"])
    lookup = nearest_in_table(node_table(a.chain_nodes(q), a.domain(q), **a.frame), fine.points, **a.frame)
    policy = a.node_policy(q, action)[lookup].astype(np.int64)
    m = fine.size
    table = direction_table(8)
    column = np.searchsorted(fine.vectors, table[policy])
    dest = fine.target[np.arange(m)[:, None], column]
    length = fine.h * np.hypot(*LATTICE_VECTORS[table[policy, 0]].T)
    rates = fitted_rates(fine.frac[np.arange(m)[:, None], column] * length[:, None], 0.1, 1.0)
    p = rates / rates.sum(axis=1, keepdims=True)
    li, lj = np.nonzero(dest >= m)
    d = dest[li, lj]
    target = np.full(len(d), failure, dtype=np.int64)
    side = d < m + 3
    ends = fine.ends[li[side], column[li[side], lj[side]]]
    states = landing_columns(geom, a.workspace.free, d[side] - m, ends, a.failure, a.unresolved)
    mapped = np.where(states == a.failure, failure, unresolved)
    for i in np.flatnonzero(states < len(a.states)):
        s = int(states[i])
        pts = entry_points[s]
        if len(pts):
            mapped[i] = offsets[s] + int(np.argmin(np.hypot(*(pts - ends[i]).T)))
    target[side] = mapped
    cols, which = np.unique(target, return_inverse=True)
    rhs = np.zeros((m, len(cols)))
    np.add.at(rhs, (li, which), p[li, lj])
    r, c = np.nonzero(dest < m)
    x = splu(identity(m, format="csc") - csc_matrix((p[r, c], (r, dest[r, c])), shape=(m, m))).solve(rhs)
    out = np.zeros((len(rows), unresolved + 1))
    out[:, cols] = x[rows]
    return out


def chain_point_mdp(a):
    """The chain itself as a point MDP: one state per sampled entry node of every entry state, the
    start node, failure and unresolved; each node's own landing distribution under each controller,
    a landing going to the nearest entry node of the state it lands in."""
    h = float(a.options["h"])
    samples = []
    for s in range(len(a.states)):
        q = int(a.states.triangle[s])
        landing = a.landing(q, a.actions(q)[0])
        samples.append(entry_samples(landing, a.triangles[q], int(a.states.edge[s]), *a.states.span[s], a.delta,
                                     h / FACTOR))
    entry_points = [a.landing(int(a.states.triangle[s]), a.actions(int(a.states.triangle[s]))[0]).points[samples[s]]
                    for s in range(len(samples))]
    offsets = np.concatenate([[0], np.cumsum([len(r) for r in samples])])
    nodes = int(offsets[-1])
    start, failure, unresolved = nodes, nodes + 1, nodes + 2
    rows_of = {}  # (q, action) -> rows (entry nodes of q's states in order, then the start node)
    for q in range(a.num_triangles):
        mine = np.flatnonzero(a.states.triangle == q)
        rows = [samples[s] for s in mine]
        if q == a.start_triangle:
            pts = a.landing(q, a.actions(q)[0]).points
            rows.append(np.array([int(np.argmin(np.hypot(*(pts - np.array(a.workspace.start)).T)))]))
        rows = np.concatenate(rows).astype(np.int64) if rows else np.zeros(0, dtype=np.int64)
        for action in a.actions(q):
            rows_of[q, action] = landing_by_point(a, q, action, rows, entry_points, offsets, failure, unresolved)
    names: dict[str, int] = {}
    choice_offsets, branch_offsets, succ, prob, actions, owners = [0], [0], [], [], [], []

    def add_state(q, index):
        for act in a.actions(q):
            row = rows_of[q, act][index]
            nz = np.flatnonzero(row > 0)
            succ.append(nz)
            prob.append(row[nz] / row[nz].sum())
            actions.append(names.setdefault(f"go{act}", len(names)))
            branch_offsets.append(branch_offsets[-1] + len(nz))
        choice_offsets.append(len(actions))
        owners.append(q)

    position = {}
    for s in range(len(a.states)):
        q = int(a.states.triangle[s])
        for _ in samples[s]:
            add_state(q, position.get(q, 0))
            position[q] = position.get(q, 0) + 1
    add_state(a.start_triangle, -1)
    for t in (failure, unresolved):
        succ.append(np.array([t]))
        prob.append(np.ones(1))
        actions.append(names.setdefault("absorb", len(names)))
        branch_offsets.append(branch_offsets[-1] + 1)
        choice_offsets.append(len(actions))
    owner = np.array(owners, dtype=np.int64)
    labels = {name: np.concatenate([a.triangulation.region[owner] == i, [False, False]])
              for i, name in enumerate(a.triangulation.region_names)}
    labels["unresolved"] = np.arange(nodes + 3) == unresolved
    p = np.concatenate(prob)
    return IMDP(choice_offsets=np.array(choice_offsets), branch_offsets=np.array(branch_offsets),
                successors=np.concatenate(succ), lower=p, upper=p, action_names=tuple(names),
                choice_actions=np.array(actions), labels=labels, initial=start)
