"""The closed-loop simulator: controller lookup vs the abstraction, failure rules, automaton reading,
reproducibility, and simulated success against the planned value range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bmdp_mc.abstraction import build
from bmdp_mc.errors import BmdpError
from bmdp_mc.ltl import to_dfa
from bmdp_mc.planning import plan
from bmdp_mc.region_automaton import RegionAutomaton, letter_valuations
from bmdp_mc.simulation import (STATUS, Geometry, HybridController, simulate, simulate_closed_loop,
                                wilson)
from bmdp_mc.triangulation import triangulate
from bmdp_mc.workspace import parse_workspace

CORRIDOR = "models/workspaces/corridor.json"


@pytest.fixture(scope="module")
def corridor():
    return build(CORRIDOR, density=200, triangles=40, jobs=1)


@pytest.fixture(scope="module")
def corridor_plan(corridor):
    return plan(corridor, "F goal")


def _strip(width=0.2, sigma=0.01):
    """A 10 x 2 strip with a goal band at x in [6, 6 + width] and a wall-free run along y = 1."""
    return parse_workspace({"bounds": [0, 0, 10, 2], "regions": {"goal": [6, 0, 6 + width, 2]},
                            "start": [1, 1], "robot": {"sigma": sigma, "umax": 1.0}, "triangles": 30})


def _automaton(ws, spec):
    dfa = to_dfa(spec)
    table = dfa.table(letter_valuations(ws.region_names, dfa.propositions))
    acc = np.zeros(dfa.num_states, dtype=bool)
    acc[sorted(dfa.accepting)] = True
    rej = np.zeros(dfa.num_states, dtype=bool)
    if dfa.rejecting_sink is not None:
        rej[dfa.rejecting_sink] = True
    return RegionAutomaton(table, dfa.initial, acc, rej)


def _constant(u):
    return lambda points, cells, states, time: np.tile(np.asarray(u, dtype=float), (len(points), 1))


def test_batched_controls_match_the_abstraction(corridor, corridor_plan):
    ctrl = HybridController(corridor, corridor_plan.hybrid)
    rng = np.random.default_rng(0)
    for q in range(corridor.num_triangles):
        pts = rng.dirichlet(np.ones(3), size=40) @ corridor.triangles[q]
        for a in corridor.actions(q):
            c = corridor.triangle_choice(q, a)
            mine = ctrl.directions[ctrl.node_policy[ctrl.first[c] + ctrl.nodes(pts, np.full(len(pts), q))]]
            assert np.array_equal(mine, corridor.control(q, a, pts))


def test_policy_controls_follow_the_product_state(corridor, corridor_plan):
    ctrl = HybridController(corridor, corridor_plan.hybrid)
    h = corridor_plan.hybrid
    live = np.flatnonzero(h.policy("pessimistic").choice >= 0)[:30]
    s_, z = h.model_state[live], h.dfa_state[live]
    q = ctrl.owner[s_]
    pts = corridor.triangulation.centroids[q]
    u = ctrl(pts, s_, z, 0.0)
    for i, s in enumerate(live):
        target = corridor.actions(int(q[i]))[h.policy("pessimistic").choice[s]]
        assert np.array_equal(u[i], corridor.control(int(q[i]), target, pts[i:i + 1])[0])
    accepting = np.flatnonzero(h.accepting[h.dfa_state] & (ctrl.owner[np.minimum(h.model_state, len(ctrl.owner) - 1)] >= 0))[:1]
    cells = h.model_state[accepting]
    assert np.isnan(ctrl(corridor.triangulation.centroids[ctrl.owner[cells]], cells, h.dfa_state[accepting], 0.0)).all()


def test_entry_cells_follow_the_switching_rule(corridor):
    """A run's state changes only when another triangle takes over, to the entry state of the point."""
    from bmdp_mc.simulation import EntryCells

    A = corridor
    cells = EntryCells(A, A.start_state, A.start_triangle)
    rng = np.random.default_rng(1)
    for _ in range(50):
        s = int(rng.integers(len(A.states)))
        q = int(A.states.triangle[s])
        pts = rng.dirichlet(np.ones(3), size=20) @ A.triangles[q]
        pts = pts + rng.normal(scale=2 * A.delta, size=pts.shape)
        after = cells.advance(np.full(len(pts), s), pts)
        nxt = A.switch(q, pts)
        for i, p in enumerate(pts):
            if nxt[i] == q or nxt[i] == A.failure:
                assert after[i] == s
                continue
            assert A.state_triangle[after[i]] == nxt[i]
            crossed = A.triangulation.neighbors[nxt[i], A.states.edge[after[i]]] == q
            resolved = A.handover(np.array([q]), p[None])[2][0]
            if resolved:  # the entry state of the edge crossed, at the point's position along it
                assert crossed and after[i] == A.states_at(nxt[i:i + 1], A.states.edge[after[i:i + 1]], p[None])[0]
            else:  # a corner zone: the nearest entry state of the triangle holding the point
                assert after[i] == A.entry_state(int(nxt[i]), p)


def test_constant_drive_reaches_the_goal_at_the_right_time():
    ws = _strip(width=1.0)
    geo = Geometry(ws, triangulate(ws))
    out = simulate_closed_loop(geo, _constant((1.0, 0.0)), _automaton(ws, "F goal"), ws.start, runs=50, seed=1)
    assert out.successes == 50
    assert out.summary()["mean_time"] == pytest.approx(5.0, abs=0.05)  # from x = 1 to x = 6 at unit speed


def test_hold_asks_the_controller_once_per_period():
    ws = _strip(width=1.0)
    geo = Geometry(ws, triangulate(ws))
    calls = []

    def controller(points, cells, states, time):
        calls.append(time)
        return np.tile((1.0, 0.0), (len(points), 1))

    out = simulate_closed_loop(geo, controller, _automaton(ws, "F goal"), ws.start, runs=5, seed=1, hold=0.1)
    assert out.successes == 5
    assert np.allclose(np.asarray(calls) / 0.1, np.round(np.asarray(calls) / 0.1), atol=1e-9)
    assert len(calls) == pytest.approx(5.0 / 0.1, abs=2)  # 5 s to the goal, one call per 100 ms
    with pytest.raises(BmdpError, match="hold must be a positive multiple of dt"):
        simulate_closed_loop(geo, controller, _automaton(ws, "F goal"), ws.start, runs=5, hold=0.0123)


def test_thin_region_crossed_within_one_step_is_read():
    ws = _strip(width=0.2)
    geo = Geometry(ws, triangulate(ws))
    out = simulate_closed_loop(geo, _constant((1.0, 0.0)), _automaton(ws, "F goal"), ws.start, runs=20, seed=1,
                               dt=0.5)
    assert out.successes == 20


def test_leaving_the_bounds_and_timeout():
    ws = _strip()
    geo = Geometry(ws, triangulate(ws))
    auto = _automaton(ws, "F goal")
    out = simulate_closed_loop(geo, _constant((-1.0, 0.0)), auto, ws.start, runs=10, seed=0)
    assert out.summary()["failures"]["bounds"] == 10
    assert out.time.max() == pytest.approx(1.0, abs=0.05)
    out = simulate_closed_loop(geo, _constant((0.0, 0.0)), auto, ws.start, runs=10, seed=0, max_time=2.0)
    assert out.summary()["failures"]["timeout"] == 10 and out.successes == 0


def test_rejected_runs():
    ws = _strip(width=1.0)
    geo = Geometry(ws, triangulate(ws))
    # state 1 (entered on the goal letter) can never accept: every run is rejected on entering the goal
    bad = RegionAutomaton(np.array([[0, 1], [1, 1]]), 0, np.array([False, False]), np.array([False, True]))
    out = simulate_closed_loop(geo, _constant((1.0, 0.0)), bad, ws.start, runs=5, seed=0)
    assert out.summary()["failures"]["rejected"] == 5
    assert out.time.max() == pytest.approx(5.0, abs=0.05)


def test_corner_cutting_is_a_collision(corridor):
    geo = Geometry(corridor.workspace, corridor.triangulation)
    # both ends free, the segment passes through the obstacle's tip at (4.5, 0.8)
    a, b = np.array([[4.3, 0.75]]), np.array([[4.7, 0.75]])
    assert corridor.workspace.in_free(np.vstack([a, b])).all()
    assert STATUS[geo.crossing(a, b)[0]] == "obstacle"
    assert geo.crossing(np.array([[1.0, 1.0]]), np.array([[1.2, 1.1]]))[0] == 0
    assert STATUS[geo.crossing(np.array([[1.0, 1.9]]), np.array([[1.0, 2.1]]))[0]] == "bounds"


def test_seeded_runs_are_reproducible(corridor, corridor_plan):
    a = simulate(corridor, corridor_plan, runs=30, seed=7)
    b = simulate(corridor, corridor_plan, runs=30, seed=7)
    c = simulate(corridor, corridor_plan, runs=30, seed=8)
    assert np.array_equal(a.status, b.status) and np.array_equal(a.time, b.time)
    assert not np.array_equal(a.time, c.time)


def test_success_within_the_value_range(corridor, corridor_plan):
    """The simulated success lies in [pessimistic lower - 3 se, optimistic upper + 3 se], and the
    corridor is (nearly) always traversed."""
    out = simulate(corridor, corridor_plan, runs=200, seed=3, record=3)
    s = out.summary()
    rate = s["success_rate"]
    se = math.sqrt(max(rate * (1 - rate), 1e-12) / s["runs"])
    assert corridor_plan.pessimistic["lower"] - 3 * se <= rate <= corridor_plan.optimistic["upper"] + 3 * se
    assert rate >= 0.97
    assert len(out.paths) == 3 and all(np.allclose(p[0], corridor.workspace.start) for p in out.paths)
    ends = [p[-1] for p, ok in zip(out.paths, out.status[:3] == 1) if ok]
    assert all(corridor.workspace.region_of(np.array([e]))[0] == 0 for e in ends)  # ended in the goal


def test_wilson_interval():
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-5)
    lo, hi = wilson(50, 100)
    assert (lo, hi) == pytest.approx((0.40383, 0.59617), abs=1e-5)
