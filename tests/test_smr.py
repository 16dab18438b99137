"""The SMR baseline: the sampled point MDP (validity, labels, failure probabilities against the
closed-form first-passage law and a Monte Carlo of the SDE), its product values against the project's
product solver and Storm's own LTL, the policy and its closed-loop simulation, seeded
reproducibility, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from scipy.stats import norm

from bmdp_mc.abstraction.montecarlo import simulate_local_exits
from bmdp_mc.baselines.smr import (
    DIRECTIONS,
    SmrController,
    SmrError,
    build_roadmap,
    crossing_probability,
    plan_smr,
    main_job_rows,
    simulate_smr,
)
from bmdp_mc.ltl import to_dfa
from bmdp_mc.region_automaton import RegionAutomaton
from bmdp_mc.simulation import Geometry, simulate_closed_loop
from bmdp_mc.triangulation import triangulate
from bmdp_mc.experiment import run_main_job
from bmdp_mc.methods import Context
from bmdp_mc.errors import PropertyError
from bmdp_mc.product import build_product
from bmdp_mc.solvers import Problem, solve
from bmdp_mc.workspace import load_workspace, parse_workspace

ROOT = Path(__file__).resolve().parents[1]
CORRIDOR = ROOT / "models" / "workspaces" / "corridor.json"
GOAL = (8.5, 6.0, 9.5, 7.5)  # the corridor's goal rectangle, as written in its JSON file
DENSITY = 150  # states per unit area: spacing ~0.08, below the 0.1 a control moves in one hold


@pytest.fixture(scope="module")
def corridor():
    return load_workspace(CORRIDOR)


@pytest.fixture(scope="module")
def roadmap(corridor):
    return build_roadmap(corridor, density=DENSITY, samples=20, seed=1)


@pytest.fixture(scope="module")
def plan(roadmap):
    return plan_smr(roadmap, "F goal")


# ---------------------------------------------------------------------------------------- the MDP
def test_mdp_is_a_valid_point_mdp(roadmap, corridor):
    mdp, n = roadmap.mdp, roadmap.num_points
    assert n == round(DENSITY * corridor.free.area)
    assert mdp.num_states == n + 1 and mdp.is_point
    assert mdp.num_transitions == roadmap.num_transitions and roadmap.successors.dtype == np.int32
    assert np.all(np.diff(mdp.choice_offsets)[:n] == len(DIRECTIONS))
    sums = np.add.reduceat(mdp.lower, mdp.branch_offsets[:-1])
    assert np.allclose(sums, 1.0, atol=1e-12)
    first = np.zeros(mdp.num_transitions, dtype=bool)
    first[mdp.branch_offsets[:-1]] = True
    assert np.all((np.diff(mdp.successors) > 0) | first[1:])  # successors of a choice distinct and ascending
    # far from the boundary no end point is weighted: frequencies are multiples of 1/samples
    far = corridor.free.boundary.distance(shapely.points(roadmap.points)) > 0.5
    c = (mdp.choice_offsets[np.flatnonzero(far)][:, None] + np.arange(len(DIRECTIONS))).ravel()
    branches = np.concatenate([np.arange(mdp.branch_offsets[i], mdp.branch_offsets[i + 1]) for i in c])
    assert np.allclose(mdp.lower[branches] * 20, np.rint(mdp.lower[branches] * 20), atol=1e-9)
    assert not np.isin(mdp.successors[branches], [n]).any()
    # the failure state is absorbing and labelled
    c = mdp.choice_offsets[n]
    assert mdp.choice_offsets[n + 1] - c == 1
    assert mdp.successors[mdp.branch_offsets[c]:mdp.branch_offsets[c + 1]].tolist() == [n]
    assert np.flatnonzero(mdp.labels["failure"]).tolist() == [n] == [roadmap.failure]
    assert mdp.initial == int(np.argmin(np.linalg.norm(roadmap.points - corridor.start, axis=1)))


def test_states_are_in_the_free_space_and_uniform(roadmap, corridor):
    p = roadmap.points
    assert corridor.in_free(p).all()
    x0, y0, x1, y1 = GOAL
    inside = (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
    share = (x1 - x0) * (y1 - y0) / corridor.free.area
    se = math.sqrt(share * (1 - share) / len(p))
    assert abs(inside.mean() - share) < 4 * se


def test_labels_are_the_regions_of_the_sampled_states(roadmap):
    p = roadmap.points
    x0, y0, x1, y1 = GOAL
    inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    assert inside.sum() > 100
    assert np.array_equal(roadmap.mdp.labels["goal"][:-1], inside)
    assert not roadmap.mdp.labels["goal"][-1]
    assert np.array_equal(roadmap.region, np.where(inside, 0, -1))


def test_drift_moves_the_end_states(roadmap):
    """Away from walls, each control's mean end state lies umax * hold along its direction."""
    mdp, p, n = roadmap.mdp, roadmap.points, roadmap.num_points
    interior = np.flatnonzero((p[:, 0] > 1) & (p[:, 0] < 3) & (p[:, 1] > 0.6) & (p[:, 1] < 1.4))
    for a in range(len(DIRECTIONS)):
        c = mdp.choice_offsets[interior] + a
        mean = np.array([
            (mdp.lower[b0:b1, None] * p[mdp.successors[b0:b1]]).sum(axis=0)
            for b0, b1 in zip(mdp.branch_offsets[c], mdp.branch_offsets[c + 1])
        ]) - p[interior]
        angle = a * math.pi / 4
        assert np.allclose(mean.mean(axis=0), 0.1 * np.array([math.cos(angle), math.sin(angle)]), atol=0.006)
        assert not np.isin(mdp.successors[mdp.branch_offsets[c[0]]:mdp.branch_offsets[c[0] + 1]], [n]).any()


def _failure(roadmap, states, action):
    """The roadmap's probability of moving to ``failure`` from each of ``states`` under ``action``."""
    bo, succ, prob = roadmap.branch_offsets, roadmap.successors, roadmap.probabilities
    c = np.asarray(states) * len(DIRECTIONS) + action
    return np.array([prob[b0:b1][succ[b0:b1] == roadmap.num_points].sum() for b0, b1 in zip(bo[c], bo[c + 1])])


def _constant(u):
    return lambda points, *rest: np.tile(u, (len(points), 1))


def test_crossing_probability_is_the_first_passage_law():
    """The closed form against a fine random-walk oracle: the exact probability (on a grid) that a
    Gaussian walk of 2000 steps drops below 0. Discrete monitoring misses some crossings: the walk lies
    below the continuous law, and within 1 % of it once the barrier is moved by Broadie, Glasserman
    and Kou's 0.5826 sigma sqrt(dt)."""
    sigma, hold, steps = 0.1, 0.1, 2000
    grid = np.arange(0.0, 0.4, 5e-5)
    dt = hold / steps
    for drift in (-1.0, 0.0, 0.7):
        width = int(math.ceil((abs(drift) * dt + 10 * sigma * math.sqrt(dt)) / 5e-5))
        offsets = np.arange(-width, width + 1) * 5e-5
        weights = norm.pdf(offsets, loc=drift * dt, scale=sigma * math.sqrt(dt)) * 5e-5
        u = (grid > 0).astype(float)
        for _ in range(steps):
            u = np.correlate(np.pad(u, width), weights, mode="valid")
            u[grid <= 0] = 0.0
        d = np.array([0.01, 0.03, 0.1])
        walk = 1 - np.interp(d, grid, u)
        exact = crossing_probability(d, np.full(3, drift), sigma, hold)
        shifted = crossing_probability(d + 0.5826 * sigma * math.sqrt(dt), np.full(3, drift), sigma, hold)
        assert np.all(walk < exact), (drift, walk, exact)
        assert np.allclose(walk, shifted, rtol=0.01, atol=0), (drift, walk, shifted)


def test_failure_at_a_straight_wall_is_the_closed_form():
    """Every state near the middle of the bottom wall of an empty box, every control: the roadmap's
    failure probability is the first-passage probability of the wall (no sampling error)."""
    ws = parse_workspace({"bounds": [0, 0, 3, 1], "start": [1.5, 0.5]})
    R = build_roadmap(ws, density=400, samples=20, seed=3)
    p = R.points
    band = np.flatnonzero((p[:, 0] > 0.6) & (p[:, 0] < 2.4) & (p[:, 1] < 0.25))
    assert band.size > 100
    for a in range(len(DIRECTIONS)):
        mu = math.sin(a * math.pi / 4)  # the control's component away from the wall (umax = 1)
        exact = crossing_probability(p[band, 1], np.full(band.size, mu), ws.robot.sigma, 0.1)
        exact[exact < 1e-15] = 0.0
        assert np.allclose(_failure(R, band, a), exact, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("state", ["wall", "corner"])
def test_failure_next_to_a_corridor_wall_matches_a_monte_carlo_of_the_sde(corridor, state):
    """The corridor's bottom wall, from the sampled state nearest to it (``wall``) and one in the corner
    at the corridor's start (``corner``): the roadmap's failure probability per control against
    60,000 paths of the SDE with Brownian-bridge crossing checks (abstraction.montecarlo). At the
    straight wall they agree within 3 standard errors; in the corner (two walls) the roadmap's sum
    over the walls may only be larger. The main simulator (5 ms Euler steps, straight segments) sees
    fewer contacts than the SDE, so the roadmap does not underestimate its failures either."""
    R = build_roadmap(corridor, density=DENSITY, samples=20, seed=1)
    p = R.points
    if state == "wall":
        pick = np.flatnonzero((p[:, 0] > 1.5) & (p[:, 0] < 2.5))
        s = pick[np.argmin(p[pick, 1])]
        box = np.array([[-20.0, 0.0], [20.0, 0.0], [0.0, 20.0]])  # the wall as one edge, the others far
    else:
        s = int(np.argmin(np.hypot(p[:, 0] - 0.04, p[:, 1] - 0.04)))
        box = None
    x = p[s]
    assert (x[1] < 0.03) if state == "wall" else (max(x) < 0.1)
    N = 60_000
    geometry = Geometry(corridor, triangulate(corridor))
    never = RegionAutomaton(np.zeros((1, 2), dtype=np.int64), 0, np.array([False]), np.array([False]))
    rng = np.random.default_rng(11)
    for a in range(len(DIRECTIONS)):
        u = np.array([math.cos(a * math.pi / 4), math.sin(a * math.pi / 4)])
        ours = float(_failure(R, [s], a)[0])
        if box is not None:
            exits = simulate_local_exits(box, _constant(u), np.tile(x, (N, 1)), sigma=0.1, dt=0.005, rng=rng,
                                         max_time=0.1)
            assert np.all(exits.edge[exits.edge >= 0] == 0)  # only the wall is ever reached
            sde = float(np.mean(exits.edge == 0))
        else:
            sde = _two_walls(x, u, N, rng)
        se = math.sqrt(max(sde * (1 - sde), 1e-12) / N)
        if state == "wall":
            assert abs(ours - sde) < 3 * se, (DIRECTIONS[a], ours, sde, se)
        else:
            assert ours > sde - 3 * se, (DIRECTIONS[a], ours, sde, se)
        euler = simulate_closed_loop(geometry, _constant(u), never, tuple(x), runs=N // 10, seed=a, max_time=0.1,
                                     hold=0.1)
        sim = float(np.isin(euler.status, (2, 3)).mean())  # obstacle or bounds
        assert ours > sim - 3 * math.sqrt(max(sim * (1 - sim), 1e-12) / (N // 10)), (DIRECTIONS[a], ours, sim)


def _two_walls(x, u, N, rng, steps=20, hold=0.1, sigma=0.1):
    """Monte Carlo of the SDE from ``x`` under control ``u`` for one hold against the walls x = 0 and
    y = 0: Euler steps (exact for a constant control) with the Brownian-bridge crossing probability of
    each wall per step."""
    dt = hold / steps
    pos = np.tile(x, (N, 1))
    hit = np.zeros(N, dtype=bool)
    for _ in range(steps):
        new = pos + u * dt + sigma * math.sqrt(dt) * rng.standard_normal(pos.shape)
        bridge = np.exp(-2 * np.maximum(pos, 0) * np.maximum(new, 0) / (sigma * sigma * dt))
        hit |= (new <= 0).any(axis=1) | (rng.random(pos.shape) < bridge).any(axis=1)
        pos = new
    return float(hit.mean())


def test_seeded_reproducibility(corridor):
    a = build_roadmap(corridor, density=20, seed=7)
    b = build_roadmap(corridor, density=20, seed=7)
    c = build_roadmap(corridor, density=20, seed=8)
    for name in ("successors", "probabilities", "branch_offsets"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert np.array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)


# ---------------------------------------------------------------------------------------- policy
def test_value_near_one_and_policy_fields(plan, roadmap):
    assert plan.value > 0.99
    assert set(plan.seconds) == {"dfa", "product", "solve"}
    Z = to_dfa("F goal").num_states
    assert plan.values.shape == (roadmap.num_points + 1, Z) and plan.action.shape == (roadmap.num_points, Z)
    live = ~(plan.automaton.accepting | plan.automaton.rejecting)
    assert np.all(plan.action[:, live] >= 0) and np.all(plan.action[:, ~live] == -1)
    assert np.all(plan.values[:, plan.automaton.accepting] == 1) and np.all(plan.values[-1, live] == 0)


@pytest.mark.parametrize("spec", ["F goal", "F (goal & X F goal)", "F (goal & X X goal)", "!goal U (goal & X !goal)"])
def test_values_equal_the_built_product(spec):
    """The DFA-block solve against the whole product built and solved by the project's IMDP tools: the
    value of every reachable product state, the number of them, and that each block's action attains
    the value (one Bellman step). ``F (goal & X X goal)`` has a DFA cycle (a block of several DFA
    states), ``!goal U ...`` a rejecting state; a coarse roadmap gives values strictly between 0 and 1."""
    R = build_roadmap(CORRIDOR, density=30, samples=10, seed=2)
    plan = plan_smr(R, spec)
    product = build_product(R.mdp, to_dfa(spec))
    solution = solve(Problem.reach(product.imdp, product.accepting))
    ms, zs = product.model_state, product.dfa_state
    assert np.allclose(plan.values[ms, zs], solution.values, atol=1e-8, rtol=0)
    assert plan.product_states == product.num_states
    assert plan.value == pytest.approx(solution.values[product.initial], abs=1e-8)
    assert ((solution.values > 0.01) & (solution.values < 0.99)).sum() > 10
    # the chosen control attains the value: sum_b p_b V(s'_b, delta(z, L(s'_b))) == V(s, z)
    live = np.flatnonzero(~product.absorbing & (ms < R.num_points))
    letter = np.append(R.region + 1, 0)
    table = plan.automaton.table
    c = ms[live] * len(DIRECTIONS) + plan.action[ms[live], zs[live]]
    got = np.array([(R.probabilities[b0:b1] * plan.values[R.successors[b0:b1], table[z, letter[R.successors[b0:b1]]]]).sum()
                    for b0, b1, z in zip(R.branch_offsets[c], R.branch_offsets[c + 1], zs[live])])
    assert np.allclose(got, plan.values[ms[live], zs[live]], atol=1e-8)


def test_value_equals_storm_ltl_on_the_smr():
    """Values against Storm's own LTL model checking of the same point MDP (Pmax), from the start and
    from states of intermediate value."""
    pytest.importorskip("stormpy")
    from test_product_check import storm_ltl

    R = build_roadmap(CORRIDOR, density=30, samples=10, seed=2)
    plan = plan_smr(R, "F goal")
    assert abs(plan.value - storm_ltl(R.mdp, 'F "goal"', maximize=True)) < 1e-8
    table, letter = plan.automaton.table, np.append(R.region + 1, 0)
    z_of = table[plan.automaton.initial, letter[:-1]]
    v = plan.values[np.arange(R.num_points), z_of]
    middle = np.flatnonzero((v > 0.01) & (v < 0.99))[:3]
    assert len(middle) >= 2  # intermediate values are compared, not only 0 and 1
    for s in middle:
        assert abs(v[s] - storm_ltl(R.mdp.replace(initial=int(s)), 'F "goal"', maximize=True)) < 1e-8


def test_controller_uses_the_nearest_sampled_state(plan, roadmap):
    ctl = SmrController(plan)
    z = plan.initial[1]
    s = np.arange(0, roadmap.num_points, 97)
    points = roadmap.points[s] + 1e-6
    u = ctl(points, np.zeros(len(s), dtype=np.int64), np.full(len(s), z), 0.0)
    angle = plan.action[s, z] * math.pi / 4
    assert np.allclose(u, np.stack([np.cos(angle), np.sin(angle)], axis=1))
    # an accepting DFA state has no action
    done = int(np.flatnonzero(plan.automaton.accepting)[0])
    assert np.isnan(ctl(points[:1], np.zeros(1, dtype=np.int64), np.array([done]), 0.0)).all()


def test_simulated_success_near_one_and_reproducible(plan):
    assert simulate_smr(plan, runs=100, seed=4).successes >= 97
    a, b = simulate_smr(plan, runs=20, seed=5), simulate_smr(plan, runs=20, seed=5)
    assert np.array_equal(a.status, b.status) and np.array_equal(a.time, b.time)


def test_main_job_rows(corridor, tmp_path):
    context = Context(corridor, tmp_path, runs=20, seed=0, density=DENSITY, jobs=1, log=lambda s: None)
    rows = main_job_rows(context, {"reach": "F goal"})
    assert [(r.method, r.spec) for r in rows] == [("smr", "reach")]
    r = rows[0].to_json()
    assert r["lower"] == r["upper"] and 0 <= r["lower"] <= 1
    assert r["states"] == round(DENSITY * corridor.free.area) and r["formula"] == "F goal"
    assert r["abstraction_seconds"] > 0
    assert r["policy_seconds"] == pytest.approx(sum(r["policy_seconds_parts"].values()))
    assert r["success_rate"] == (20 - sum(r["failures"].values())) / 20


def test_main_job_table_and_json_have_the_smr_rows(tmp_path):
    """The main job finds the method by name (``--with-smr``) and writes its rows to table.md and JSON."""
    import json

    rows = run_main_job(CORRIDOR, out=tmp_path, runs=5, seed=1, density=DENSITY, methods=("smr",),
                        specs={"reach": "F goal", "twice": "F (goal & X F goal)"})
    assert [(r.method, r.spec) for r in rows] == [("smr", "reach"), ("smr", "twice")]
    assert rows[0].abstraction_seconds == rows[1].abstraction_seconds  # one roadmap serves both specs
    table = (tmp_path / "table.md").read_text()
    assert "| smr | reach |" in table and "| smr | twice |" in table
    saved = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert [r["method"] for r in saved] == ["smr", "smr"] and saved[1]["lower"] == rows[1].lower


def test_with_smr_flag_selects_these_rows():
    from bmdp_mc import experiment
    from bmdp_mc.cli import build_parser

    assert build_parser().parse_args(["run", "--with-smr"]).with_smr
    assert experiment.method_rows("smr") is main_job_rows


# ---------------------------------------------------------------------------------------- errors
@pytest.mark.parametrize("kwargs, word", [
    ({"density": 0}, "density"), ({"density": float("nan")}, "density"), ({"samples": 0}, "samples"),
    ({"hold": -1.0}, "hold"), ({"seed": -1}, "seed"), ({"density": 1e-6}, "no sampled state"),
])
def test_bad_options(corridor, kwargs, word):
    with pytest.raises(SmrError, match=word):
        build_roadmap(corridor, **kwargs)


def test_unknown_atom_lists_the_regions(roadmap):
    with pytest.raises(PropertyError, match="'p9'.*regions are: goal"):
        plan_smr(roadmap, "F p9")


def test_work_beyond_the_available_memory_is_refused(corridor, roadmap, monkeypatch):
    """A roadmap or a product solve estimated above the memory available is refused before it starts."""
    from bmdp_mc.baselines import smr

    monkeypatch.setattr(smr, "_BUILD_BYTES", 10**15)
    with pytest.raises(SmrError, match="roadmap at density 150 with 20 samples .* would need about"):
        build_roadmap(corridor, density=DENSITY)
    monkeypatch.setattr(smr, "_SOLVE_BYTES", 10**15)
    with pytest.raises(SmrError, match="solving the SMR product of 'F goal'"):
        plan_smr(roadmap, "F goal")
