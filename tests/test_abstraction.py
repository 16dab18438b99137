"""The entry-state abstraction: structure, the landing distributions behind the intervals, soundness
against the chain itself as a point MDP, the switching rule, files and determinism."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from bmdp_mc.abstraction import build, load
from bmdp_mc.abstraction.build import ORIGIN, landing_chain

from bmdp_mc.abstraction.chain import triangle_chain
from bmdp_mc.abstraction.controllers import TIME_WEIGHT, solve_batch
from bmdp_mc.abstraction.entry import (
    FACTOR, entry_limits, entry_samples, interval_samples, landing_columns, landing_keys, point_limits,
    state_intervals,
)
from bmdp_mc.abstraction.validate import entry_point, validate
from chain_oracle import chain_point_mdp
from bmdp_mc.errors import AbstractionFileError
from bmdp_mc.planning import plan
from bmdp_mc.solvers import Problem, solve


def _merged(a, state, action, landing, rows):
    """The landing probabilities of ``rows`` per listed successor of ``state`` (others into unresolved)."""
    iv = a.state_intervals(state, action)
    out = {s: np.zeros(len(rows)) for s in iv}
    for i, c in enumerate(landing.columns):
        key = int(c) if int(c) in iv else a.unresolved
        out.setdefault(key, np.zeros(len(rows)))
        out[key] += landing.probs[rows, i]
    return iv, out


def test_intervals_are_valid_pseudo_distributions(small):
    m = small.imdp
    assert np.all((0 <= m.lower) & (m.lower <= m.upper) & (m.upper <= 1))
    c = m.branch_choice
    lo = np.bincount(c, weights=m.lower, minlength=m.num_choices)
    hi = np.bincount(c, weights=m.upper, minlength=m.num_choices)
    assert np.all(lo <= 1 + 1e-9) and np.all(hi >= 1 - 1e-9)
    assert m.num_states == len(small.states) + 3
    assert m.labels["failure"][small.failure] and m.labels["unresolved"][small.unresolved]
    assert m.initial == small.start_state


def test_every_edge_with_a_neighbour_has_graded_symmetric_segments(small):
    st, tri = small.states, small.triangulation
    for q in range(small.num_triangles):
        for k in range(3):
            r = tri.neighbors[q, k]
            if r < 0:
                assert st.first[q, k] == -1
                continue
            j = int(np.flatnonzero(tri.neighbors[r] == q)[0])
            mine = np.flatnonzero((st.triangle == q) & (st.edge == k))
            theirs = np.flatnonzero((st.triangle == r) & (st.edge == j))
            assert len(mine) == len(theirs) >= 1
            inner = st.span[mine][1:, 0]
            length = float(np.hypot(*(tri.points[q, (k + 1) % 3] - tri.points[q, k])))
            np.testing.assert_allclose(np.sort(length - st.span[theirs][:-1, 1]), inner, atol=1e-9)


def test_landing_distribution_sums_to_one_and_matches_the_coarse_exit_probabilities(small):
    a = small
    h = float(a.options["h"])
    for q in [0, 17, 41]:
        for action in a.actions(q):
            landing = a.landing(q, action)
            np.testing.assert_allclose(landing.probs.sum(axis=1), 1.0, atol=1e-9)
            assert landing.probs.min() >= -1e-12
            # the coarse chain on the same domain under the same controller: exit through each side
            dom = a.domain(q)
            chain = triangle_chain(dom, h=h, sigma=0.1, umax=1.0, origin=tuple(np.array(ORIGIN) * h))
            targets = [k for k in range(3) if a.triangulation.neighbors[q, k] >= 0]
            (policy, exits), = [r for r, k in zip(solve_batch([dom], [chain], [targets], time_cost=TIME_WEIGHT / h,
                                                                diffusion=0.005, umax=1.0), targets)
                                 if a.triangulation.neighbors[q, k] == action]
            assert np.array_equal(policy, a.node_policy(q, action))
            k = targets[a.actions(q).index(action)]
            owner = np.where(np.isin(landing.columns, a.states_of(action)), 1.0, 0.0)
            into_target = landing.probs @ owner
            deep = np.flatnonzero(np.min(dom_distance(dom, chain.nodes), axis=1) > 3 * h)
            fine_at = np.argmin(np.hypot(*(landing.points[:, None] - chain.nodes[None, deep]).T), axis=1)
            assert np.max(np.abs(into_target[fine_at] - exits[deep, k])) < 0.05


def dom_distance(dom, points):
    from bmdp_mc.abstraction.montecarlo import edge_frames

    normal, offset = edge_frames(dom)
    return points @ normal.T - offset


def test_entry_intervals_contain_the_chain_values_of_their_entry_points(small):
    a = small
    h, delta = float(a.options["h"]), a.delta
    for s in range(0, len(a.states), 7):
        q, e = int(a.states.triangle[s]), int(a.states.edge[s])
        lo_t, hi_t = a.states.span[s]
        for action in a.actions(q):
            landing = a.landing(q, action)
            rows = entry_samples(landing, a.triangles[q], e, lo_t, hi_t, delta, h / FACTOR)
            if not len(rows):
                continue
            iv, values = _merged(a, s, action, landing, rows)
            for succ, (lo, hi) in iv.items():
                assert np.all(values[succ] >= lo - 1e-12) and np.all(values[succ] <= hi + 1e-12)
            assert set(values) <= set(iv) | {succ for succ, v in values.items() if v.max() == 0}


def test_an_exit_within_the_window_of_a_segment_boundary_counts_for_both_segments(small):
    a = small
    h = float(a.options["h"])
    w = h / FACTOR
    q, k = next((q, k) for q in range(a.num_triangles) for k in range(3)
                if a.triangulation.neighbors[q, k] >= 0 and len(a.states.span[a.states.first[q, k]:]) > 2)
    geom = a.geometry(q)
    p0, p1 = a.triangles[q, k], a.triangles[q, (k + 1) % 3]
    u = (p1 - p0) / np.hypot(*(p1 - p0))
    outward = np.array([u[1], -u[0]])
    b = float(geom.breaks[k][1])
    points = np.array([p0 + t * u + a.delta * outward for t in (b + 0.3 * w, b + 1.5 * w, b - 1.5 * w)])
    keys = landing_keys(geom, a.workspace.free, np.full(3, k), points, a.failure, a.unresolved, w)
    plain = landing_columns(geom, a.workspace.free, np.full(3, k), points, a.failure, a.unresolved)
    assert set(keys[0][keys[0] >= 0]) == {plain[1], plain[2]} and plain[1] != plain[2]
    assert list(keys[1]) == [plain[1], -1, -1] and list(keys[2]) == [plain[2], -1, -1]


def test_entry_states_reaching_an_obstacle_can_fail_surely(small):
    a = small
    h = float(a.options["h"])
    walled = 0
    for s in range(len(a.states)):
        q, e = int(a.states.triangle[s]), int(a.states.edge[s])
        geom = a.geometry(q)
        limits = entry_limits(geom, a.workspace.free, e, *a.states.span[s], a.delta, h / FACTOR, a.failure,
                              a.unresolved)
        if not any(list(key) == [a.failure, -1, -1] for key in limits):
            continue
        walled += 1
        for action in a.actions(q):
            iv = a.state_intervals(s, action)
            assert iv[a.failure][1] == 1.0
            assert all(lo == 0.0 for succ, (lo, hi) in iv.items() if succ != a.failure)
    assert walled > 0


def test_intervals_at_a_point_and_the_hull(small):
    a = small
    q = int(a.states.triangle[0])
    action = a.actions(q)[0]
    x = entry_point(a, q, np.random.default_rng(0), near_end=False)
    s = a.entry_state(q, x)
    assert a.states.triangle[s] == q
    local = a.intervals(q, action, entry=x)
    hull = a.intervals(q, action)
    for key, (lo, hi) in local.items():
        assert hull[key][0] <= lo + 1e-12 and hi <= hull[key][1] + 1e-12
    start = a.intervals(a.start_triangle, a.actions(a.start_triangle)[0], entry=np.array(a.workspace.start))
    assert set(start) <= set(a.intervals(a.start_triangle, a.actions(a.start_triangle)[0]))


def test_switching_rule(small):
    a = small
    tri = a.triangulation
    q = next(q for q in range(a.num_triangles) if (tri.neighbors[q] >= 0).all())
    k = 0
    r = int(tri.neighbors[q, k])
    p0, p1 = a.triangles[q, k], a.triangles[q, 1]
    mid = 0.5 * (p0 + p1)
    u = (p1 - p0) / np.hypot(*(p1 - p0))
    inward = np.array([-u[1], u[0]])
    pts = np.array([mid + 0.5 * a.delta * inward, mid - 0.5 * a.delta * inward, mid - 1.5 * a.delta * inward])
    assert a.switch(q, pts).tolist() == [q, q, r]
    outside = np.array([[-1.0, -1.0]])
    assert a.switch(q, outside).tolist() == [a.failure]
    nxt, edge, resolved = a.handover(np.array([q]), pts[2:])
    assert resolved[0] and tri.neighbors[r, edge[0]] == q
    assert a.states_at(nxt, edge, pts[2:])[0] == a.entry_state(r, pts[2])


@pytest.mark.slow
def test_the_chain_as_a_point_mdp_lies_inside_the_range(small):
    """On the small workspace the chain itself (every sampled entry node a state of its own) is a point
    MDP; its optimal value lies inside the abstraction's range at the start."""
    model = chain_point_mdp(small)
    goal = model.labels["goal"]
    lower_value = solve(Problem.reach(model, goal, nature="min")).values[model.initial]
    upper_value = solve(Problem.reach(model, goal | model.labels["unresolved"], nature="max")).values[model.initial]
    result = plan(small, "F goal")
    assert result.pessimistic["lower"] <= lower_value + 1e-9
    assert upper_value <= result.optimistic["upper"] + 1e-9
    assert result.pessimistic["lower"] > 0.5  # informative, not [0, 1]


def test_save_load_round_trip_is_bitwise(small, tmp_path):
    path = tmp_path / "a.npz"
    small.save(path)
    back = load(path)
    for name in ("choice_offsets", "branch_offsets", "successors", "lower", "upper", "choice_actions"):
        assert np.array_equal(getattr(back.imdp, name), getattr(small.imdp, name))
    for name in ("node_offsets", "nodes", "choice_edge", "choice_node_offsets", "policy"):
        assert np.array_equal(getattr(back, name), getattr(small, name))
    for name in ("triangle", "edge", "segment", "span", "first"):
        assert np.array_equal(getattr(back.states, name), getattr(small.states, name))
    assert back.options == small.options and back.start_triangle == small.start_triangle


def test_old_construction_files_are_refused_with_the_command_to_rebuild(small, tmp_path):
    path = tmp_path / "old.npz"
    small.save(path)
    with np.load(path) as data:
        members = {k: data[k] for k in data.files}
    members["format"] = np.array("bmdp_mc-abstraction/1")
    np.savez(path, **members)
    with pytest.raises(AbstractionFileError, match="older construction.*bmdp-mc abstract"):
        load(path)
    small.save(path)
    with np.load(path) as data:
        members = {k: data[k] for k in data.files}
    meta = json.loads(members["meta"].tobytes())
    meta["options"]["construction"] = 3
    members["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(path, **members)
    with pytest.raises(AbstractionFileError, match="construction 3 .* uses 4; rebuild it with: bmdp-mc abstract"):
        load(path)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(AbstractionFileError, match="not an abstraction file"):
        load(bad)
    broken = tmp_path / "broken.npz"
    small.save(broken)
    with zipfile.ZipFile(broken) as z:
        kept = {n: z.read(n) for n in z.namelist() if n != "state_first.npy"}
    with zipfile.ZipFile(broken, "w") as z:
        for n, data in kept.items():
            z.writestr(n, data)
    with pytest.raises(AbstractionFileError, match="state_first"):
        load(broken)


def test_same_result_for_one_and_two_jobs(small, small_file):
    two = build(small_file, density=300, jobs=2)
    for name in ("successors", "lower", "upper"):
        assert np.array_equal(getattr(two.imdp, name), getattr(small.imdp, name))
    assert np.array_equal(two.policy, small.policy)


def test_landing_chain_recomputes_the_build_bitwise(small):
    q = small.start_triangle
    for action in small.actions(q):
        landing = landing_chain(small, q, action)
        start = np.array(small.workspace.start)
        near = np.flatnonzero(np.hypot(*(landing.points - start).T) <= 1.5 * small.options["h"])
        geom = small.geometry(q)
        limits = point_limits(geom, small.workspace.free, start, small.options["h"] / FACTOR, small.failure,
                              small.unresolved)
        succ, lo, hi = state_intervals(*interval_samples(landing, near if len(near) else np.array([0]), limits),
                                       small.unresolved)
        c = small.imdp.choice_offsets[small.start_state] + small.actions(q).index(action)
        b0, b1 = small.imdp.branch_offsets[c], small.imdp.branch_offsets[c + 1]
        assert np.array_equal(small.imdp.successors[b0:b1], succ)
        assert np.array_equal(small.imdp.lower[b0:b1], lo) and np.array_equal(small.imdp.upper[b0:b1], hi)


def test_monte_carlo_validation_at_entry_and_interior_points(small, tmp_path, capsys):
    report = validate(small, pairs=12, paths=600, seed=4)
    assert report.checks_entry > 0 and report.checks_interior > 0
    assert report.share_inside >= 0.99 and report.max_excess < 0.02
    assert report.mean_gap < 0.05
    from bmdp_mc.cli import main

    path = tmp_path / "s.npz"
    small.save(path)
    code = main(["validate", str(path), "--pairs", "3", "--paths", "200", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1) and {"share_inside_entry", "share_inside_interior", "checks"} <= set(out)


def test_rows_pack_and_join_keep_every_choice_in_order():
    from bmdp_mc.abstraction.intervals import Rows

    rows = [(np.array([3, 1]), np.array([0.1, 0.2]), np.array([0.5, 0.9])), (np.array([7]), np.ones(1), np.ones(1))]
    a, b = Rows.pack(rows[:1]), Rows.pack(rows[1:])
    blocks = [a, Rows.pack([]), b]
    joined = Rows.join(blocks)
    assert blocks == [None, None, None]  # emptied: each block given back once copied
    assert joined.lengths.tolist() == [2, 1] and joined.successors.tolist() == [3, 1, 7]
    assert joined.lower.tolist() == [0.1, 0.2, 1.0] and joined.upper.tolist() == [0.5, 0.9, 1.0]
    assert joined.successors.dtype == np.int64 and Rows.join([]).num_choices == 0
