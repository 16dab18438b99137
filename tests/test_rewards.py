"""Expected rewards on interval MDPs: hand-worked models, Storm on random models, and an independent
vertex-enumeration linear-programming oracle where Storm cannot answer (zero lower bounds)."""

from itertools import permutations
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

import bmdp_mc
from bmdp_mc.errors import PropertyError
from bmdp_mc.imdp import IMDP, Rewards
from bmdp_mc.solvers._random import random_imdp
from bmdp_mc.solvers import Controller, Problem, Storm, compare, solve, solve_natures
from bmdp_mc.solvers.storm import absorbing_targets

EXAMPLES = Path(__file__).resolve().parents[1] / "models" / "examples"
ROBOT = EXAMPLES / "interval_robot.prism"
ZERO = EXAMPLES / "reward_zero_lower.prism"


def _random_rewards(model: IMDP, rng, zero_fraction=0.3) -> Rewards:
    state = rng.uniform(0, 2, model.num_states) * (rng.random(model.num_states) > zero_fraction)
    action = rng.uniform(0, 1, model.num_choices) * (rng.random(model.num_choices) > 0.5)
    return Rewards(state=state, action=action)


def _follow(model: IMDP, policy: np.ndarray, state: int, target: np.ndarray, steps: int = 50) -> bool:
    """Whether following ``policy`` on the support graph of its choices can reach ``target`` from ``state``."""
    seen, frontier = {state}, [state]
    for _ in range(steps):
        nxt = []
        for s in frontier:
            c = model.choice_offsets[s] + policy[s]
            b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
            for t, hi in zip(model.successors[b0:b1], model.upper[b0:b1]):
                if hi > 0 and int(t) not in seen:
                    seen.add(int(t))
                    nxt.append(int(t))
        frontier = nxt
    return bool(target[list(seen)].any())


# ---------------------------------------------------------------------- hand-worked
@pytest.mark.parametrize(
    "prop, lower, upper",
    [
        # s4 -> s5 in one step (1); s1: go 1/(1-p_self), p_self in [0.2, 0.3]; jump 1 + p4, p4 in [0.4, 0.6]
        # s0: jump 1 + 0.2 v1 + 0.2 v4 beats go 1/0.7 + v1
        ('R{"steps"}min=? [F "target" | "home"]', 1.2 + 0.2 * 1.25, 1.2 + 0.2 / 0.7),
        # to home only: v4 = 2 (back), v1 = 1/(1-p_self), v0 = 1 + 0.2 v1 + 0.2 * 2
        ('R{"steps"}min=? [F "home"]', 1.4 + 0.2 * 1.25, 1.4 + 0.2 / 0.7),
        # the controller can shuttle s4 <-> s5 for ever without reaching home
        ('R{"steps"}max=? [F "home"]', np.inf, np.inf),
        # fuel: jump costs 2, go 1, back nothing (s4 backs into s3 at no cost); at s0 jump:
        # 2 + 0.2 * (go at s1: 1/(1-p_self)) + 0.2 * 0
        ('R{"fuel"}min=? [F s=2 | s=3 | s=5]', 2 + 0.2 * 1.25, 2 + 0.2 / 0.7),
    ],
)
def test_robot_expected_rewards(prop, lower, upper):
    result = bmdp_mc.check(ROBOT, prop, constants={"eps": 0.1}, engine="both")
    assert result.lower == pytest.approx(lower, abs=1e-8)
    assert result.upper == pytest.approx(upper, abs=1e-8)
    assert result.comparison == "unbounded" and result.agrees


def test_zero_lower_bounds_give_finite_and_infinite_values():
    # Rmin with a: nature minimising the cost sends 0.6 to goal each step (1/0.6), maximising keeps all on s0
    result = bmdp_mc.check(ZERO, 'Rmin=? [F "goal"]', engine="both")
    assert (result.lower, result.upper) == (pytest.approx(1 / 0.6, abs=1e-9), np.inf)
    assert result.lower_policy[0] == 0  # action a: b risks the trap
    assert result.comparison == "bounded k=100" and result.agrees
    # b reaches goal or trap in one step; a may loop for ever (nature maximising), or reach goal at 1/0.6
    both = bmdp_mc.check(ZERO, 'Rmin=? [F "goal" | "trap"]')
    assert (both.lower, both.upper) == (pytest.approx(1 / 0.6, abs=1e-9), pytest.approx(3.0))
    assert bmdp_mc.check(ZERO, 'Rmax=? [F "goal"]').lower == np.inf


def test_zero_reward_loop_is_not_a_way_out():
    """Value iteration from below would stay at 0 on a's zero-reward self-loop; the value is 1 (via b)."""
    model = IMDP.from_dict({0: {"a": {0: 1.0}, "b": {1: 1.0}}, 1: {"x": {2: 1.0}}, 2: {"y": {2: 1.0}}}, labels={"goal": [2]})
    rewards = Rewards(state=np.array([0.0, 1.0, 0.0]))
    low, high = solve_natures(Problem.reward(model, rewards, model.labels["goal"], controller="min"))
    assert low.values.tolist() == high.values.tolist() == [1.0, 1.0, 0.0]
    assert low.policy[0] == high.policy[0] == 1  # b: the looping a attains the same Bellman value
    assert _follow(model, low.policy, 0, model.labels["goal"])
    # nature's own zero-reward loop: s0 -> {[0,1]: s0, [0,1]: s1}; minimising, nature must leave
    model = IMDP.from_dict({0: {"a": {0: (0.0, 1.0), 1: (0.0, 1.0)}}, 1: {"x": {2: 1.0}}, 2: {"y": {2: 1.0}}}, labels={"goal": [2]})
    low, high = solve_natures(Problem.reward(model, rewards, model.labels["goal"], controller="min"))
    assert low.values.tolist() == [1.0, 1.0, 0.0]
    assert high.values.tolist() == [np.inf, 1.0, 0.0]


def test_cumulative_rewards_by_hand():
    model = IMDP.from_dict({0: {"a": {0: (0.2, 0.6), 1: (0.4, 0.8)}}, 1: {"x": {1: 1.0}}})
    rewards = Rewards(state=np.array([1.0, 0.0]), action=np.array([0.5, 2.0]))
    # v_k(0) = 1.5 + p v_{k-1}(0) + (1-p) 2 (k-1): nature min/max picks p
    low = solve(Problem.cumulative(model, rewards, 2, nature="min")).values[0]
    high = solve(Problem.cumulative(model, rewards, 2, nature="max")).values[0]
    assert low == pytest.approx(1.5 + min(0.2 * 1.5 + 0.8 * 2, 0.6 * 1.5 + 0.4 * 2))
    assert high == pytest.approx(1.5 + max(0.2 * 1.5 + 0.8 * 2, 0.6 * 1.5 + 0.4 * 2))
    assert solve(Problem.cumulative(model, rewards, 0)).values.tolist() == [0.0, 0.0]


def test_reward_errors():
    with pytest.raises(PropertyError, match="no reward structure 'nope'; it has: 'fuel', 'steps'"):
        bmdp_mc.check(ROBOT, 'R{"nope"}max=? [F "home"]', constants={"eps": 0.1})
    with pytest.raises(PropertyError, match="name the reward structure"):
        bmdp_mc.check(ROBOT, 'Rmax=? [F "home"]', constants={"eps": 0.1})
    model = IMDP.from_dict({0: {"a": {0: 1.0}}}, labels={"goal": [0]})
    with pytest.raises(PropertyError, match="has 0: none"):
        bmdp_mc.check(model, 'Rmax=? [F "goal"]')


# ---------------------------------------------------------------------- Storm on random models
@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("maximize", [True, False])
def test_random_graph_preserving_rewards_match_storm(seed, maximize):
    rng = np.random.default_rng(seed)
    model = random_imdp(40, choices=3, successors=3, goal_fraction=0.1, trap_fraction=0.05 * (seed % 3), seed=seed)
    rewards = _random_rewards(model, rng)
    target = model.labels["goal"]
    low, high = solve_natures(Problem.reward(model, rewards, target, controller=Controller.of(maximize)))
    assert np.all(low.values <= high.values + 1e-9)
    compared = compare(Problem.reward(model, rewards, target, controller=Controller.of(maximize)),
                       given=(low.values, high.values))
    assert compared.max_abs_diff <= 1e-6, compared.comparison
    if maximize or compared.comparison == "unbounded":
        assert compared.comparison == "unbounded"
        assert np.array_equal(np.isinf(low.values), np.isinf(compared.storm_lower))
        assert np.array_equal(np.isinf(high.values), np.isinf(compared.storm_upper))


def test_random_models_exercise_infinite_values_and_storm_unbounded():
    """The random cases above include infinite and finite values under each resolution, and Storm answers
    unbounded for most of them (it refuses Rmin with end components: those are compared bounded)."""
    kinds, unbounded = set(), 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        model = random_imdp(40, choices=3, successors=3, goal_fraction=0.1, trap_fraction=0.05 * (seed % 3), seed=seed)
        rewards = _random_rewards(model, rng)
        for maximize in (True, False):
            problem = Problem.reward(model, rewards, model.labels["goal"], controller=Controller.of(maximize))
            low, high = solve_natures(problem)
            kinds |= {(maximize, "inf", bool(np.isinf(v.values).any())) for v in (low, high)}
            kinds |= {(maximize, "finite", bool(np.isfinite(v.values[~model.labels["goal"]]).any())) for v in (low, high)}
            unbounded += compare(problem).comparison == "unbounded"
    for maximize in (True, False):
        assert (maximize, "inf", True) in kinds and (maximize, "finite", True) in kinds
    assert unbounded >= 10


@pytest.mark.parametrize("seed", range(4))
def test_random_cumulative_rewards_match_storm(seed):
    rng = np.random.default_rng(100 + seed)
    model = random_imdp(30, choices=3, successors=3, zero_fraction=0.3, seed=100 + seed)
    rewards = _random_rewards(model, rng)
    for maximize in (True, False):
        problem = Problem.cumulative(model, rewards, 7, controller=Controller.of(maximize))
        low, high = solve_natures(problem)
        s_low, s_high = (s.values for s in solve_natures(problem, Storm(policy=False)))
        assert np.max(np.abs(low.values - s_low)) <= 1e-9 and np.max(np.abs(high.values - s_high)) <= 1e-9


def test_absorbing_targets_keeps_the_rest():
    model = random_imdp(20, seed=3)
    rewards = _random_rewards(model, np.random.default_rng(3))
    target = model.labels["goal"] | (np.arange(20) == model.initial + 1)
    absorbed, kept = absorbing_targets(model, rewards, target)
    for s in range(20):
        if target[s]:
            assert absorbed.to_dict()[s] == {"absorb": {s: (1.0, 1.0)}}
            assert kept.state[s] == 0
        else:
            assert absorbed.to_dict()[s] == model.to_dict()[s]


# ---------------------------------------------------------------------- vertex-enumeration oracle
def _vertex_mdp(model: IMDP):
    """Per state, the list of (choice, distribution over successors) for every vertex of each choice's
    interval polytope (greedy filling in every order of the successors)."""
    out = {s: [] for s in range(model.num_states)}
    for s in range(model.num_states):
        for c in range(model.choice_offsets[s], model.choice_offsets[s + 1]):
            b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
            succ, lo, hi = model.successors[b0:b1], model.lower[b0:b1], model.upper[b0:b1]
            seen = set()
            for order in permutations(range(len(succ))):
                p, rest = lo.copy(), 1.0 - lo.sum()
                for i in order:
                    add = min(hi[i] - lo[i], rest)
                    p[i] += add
                    rest -= add
                key = tuple(np.round(p, 12))
                if key not in seen:
                    seen.add(key)
                    out[s].append((c, dict(zip(succ.tolist(), p.tolist()))))
    return out


def _oracle(model: IMDP, rc: np.ndarray, target: np.ndarray, minimise: bool) -> np.ndarray:
    """Expected reward until ``target`` when controller and nature cooperate to minimise (``minimise``) or to
    maximise it, by linear programming on the vertex MDP (paths missing the target count as infinite)."""
    n = model.num_states
    actions = _vertex_mdp(model)
    support = {s: [{t for t, p in dist.items() if p > 1e-12} for _, dist in actions[s]] for s in range(n)}
    if minimise:  # finite iff the target can be reached almost surely: greatest fixed point of attractors
        Y = np.ones(n, dtype=bool)
        while True:
            X = target.copy()
            changed = True
            while changed:
                changed = False
                for s in range(n):
                    if not X[s] and Y[s] and any(sup <= set(np.flatnonzero(Y)) and any(X[t] for t in sup) for sup in support[s]):
                        X[s] = changed = True
            if np.array_equal(X, Y):
                break
            Y = X
    else:  # finite iff no joint strategy can avoid the target with positive probability
        Z = ~target
        changed = True
        while changed:
            changed = False
            for s in np.flatnonzero(Z):
                if not any(sup <= set(np.flatnonzero(Z)) for sup in support[s]):
                    Z[s], changed = False, True
        bad = Z.copy()
        changed = True
        while changed:
            changed = False
            for s in range(n):
                if not bad[s] and not target[s] and any(any(bad[t] for t in sup) for sup in support[s]):
                    bad[s] = changed = True
        Y = ~bad
    free = [s for s in range(n) if Y[s] and not target[s]]
    index = {s: i for i, s in enumerate(free)}
    rows, rhs = [], []
    for s in free:
        for (c, dist), sup in zip(actions[s], support[s]):
            if minimise and not sup <= set(np.flatnonzero(Y)):
                continue
            row = np.zeros(len(free))
            row[index[s]] += 1.0
            for t, p in dist.items():
                if t in index:
                    row[index[t]] -= p
            sign = 1.0 if minimise else -1.0  # minimise: x <= r + P x; maximise: x >= r + P x
            rows.append(sign * row)
            rhs.append(sign * rc[c])
    values = np.full(n, np.inf)
    values[target] = 0.0
    if free:
        cost = -np.ones(len(free)) if minimise else np.ones(len(free))
        lp = linprog(cost, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=(0, None), method="highs")
        assert lp.status == 0, lp.message
        values[free] = lp.x
    return values


@pytest.mark.parametrize("seed", range(12))
def test_zero_lower_bound_rewards_match_the_vertex_oracle(seed):
    rng = np.random.default_rng(200 + seed)
    model = random_imdp(8, choices=2, successors=3, zero_fraction=0.4, goal_fraction=0.15,
                        trap_fraction=0.1 * (seed % 2), seed=200 + seed)
    rewards = _random_rewards(model, rng, zero_fraction=0.5)
    target = model.labels["goal"]
    rc = rewards.state[model.choice_state] + rewards.action
    both_min = solve(Problem.reward(model, rewards, target, controller="min", nature="min"))
    both_max = solve(Problem.reward(model, rewards, target, nature="max"))
    expected_min = _oracle(model, rc, target, minimise=True)
    expected_max = _oracle(model, rc, target, minimise=False)
    assert np.array_equal(np.isinf(both_min.values), np.isinf(expected_min))
    assert np.array_equal(np.isinf(both_max.values), np.isinf(expected_max))
    finite = np.isfinite(expected_min)
    assert np.allclose(both_min.values[finite], expected_min[finite], atol=1e-7)
    finite = np.isfinite(expected_max)
    assert np.allclose(both_max.values[finite], expected_max[finite], atol=1e-7)
    # the game resolutions lie between the cooperative ones, and agree with Storm on F<=k-style bounds
    for maximize in (True, False):
        low, high = solve_natures(Problem.reward(model, rewards, target, controller=Controller.of(maximize)))
        assert np.all(both_min.values <= low.values + 1e-9) and np.all(high.values <= both_max.values + 1e-9)
        compared = compare(Problem.reward(model, rewards, target, controller=Controller.of(maximize)))
        assert compared.comparison == "bounded k=100" and compared.max_abs_diff <= 1e-6


def test_end_component_model_storm_refuses_rmin():
    """Like Storm's robust tests (a retry loop 0 -> 1 -> 2 -> 0 and a self-loop at 1), on our own model:
    Pmax = 1 (retry for ever), Pmin: stay at 1 or retry; Rmin: go, next, back (staying at 1 costs nothing
    but never reaches the target): v0 = 1 + 0.5 (1 + v0) + 0.2 (1 + v0); from below, iteration would
    stop at v1 = 0 (the free self-loop) and give v0 = 1.5."""
    model = EXAMPLES / "end_component.drn"
    pmax = bmdp_mc.check(model, 'Pmax=? [F "target"]', engine="both")
    assert (pmax.lower, pmax.upper) == (pytest.approx(1.0), pytest.approx(1.0)) and pmax.agrees
    pmin = bmdp_mc.check(model, 'Pmin=? [F "target"]', engine="both")  # v0 = 0.3 + 0.2 min(p3, v0)
    assert (pmin.lower, pmin.upper) == (pytest.approx(0.3 + 0.2 * 0.3), pytest.approx(0.3 / 0.8)) and pmin.agrees
    rmin = bmdp_mc.check(model, 'Rmin=? [F "target"]', engine="both")
    assert (rmin.lower, rmin.upper) == (pytest.approx(1.7 / 0.3), pytest.approx(1.7 / 0.3))
    assert rmin.comparison == "bounded k=100" and rmin.agrees  # Storm: no upper reward bounds on interval models
    assert [rmin.model.action_of(rmin.model.choice_offsets[s] + rmin.lower_policy[s]) for s in range(3)] == ["go", "next", "back"]
    rmax = bmdp_mc.check(model, 'Rmax=? [F "target"]', engine="both")
    assert rmax.lower == rmax.upper == np.inf and rmax.comparison == "unbounded" and rmax.agrees


def _restricted(model: IMDP, choice_of_state) -> IMDP:
    """The interval Markov chain of ``model`` under a memoryless controller (one choice per state)."""
    full = model.to_dict()
    return IMDP.from_dict(
        {s: {model.action_of(c): full[s][model.action_of(c)]} for s, c in enumerate(choice_of_state)},
        labels=model.labels,
        initial=model.initial,
    )


@pytest.mark.parametrize("seed", range(8))
def test_zero_lower_bound_games_match_strategy_enumeration(seed):
    """Controller against nature: enumerate the controller's memoryless strategies, solve nature's side of
    each with the vertex oracle, and take the controller's best per state."""
    from itertools import product as cartesian

    rng = np.random.default_rng(300 + seed)
    exits = 0.3 * (seed % 2 == 0)  # even seeds: every choice may exit to goal or trap, both targets
    model = random_imdp(6, choices=2, successors=3, zero_fraction=0.4, goal_fraction=0.2, trap_fraction=0.15,
                        exits=exits, seed=300 + seed)
    rewards = _random_rewards(model, rng, zero_fraction=0.5)
    target = model.labels["goal"] | (model.labels["trap"] if exits else False)
    rc = rewards.state[model.choice_state] + rewards.action
    per_state = [range(model.choice_offsets[s], model.choice_offsets[s + 1]) for s in range(model.num_states)]
    # Rmax, nature minimising (nature's side alone is a minimisation) and Rmin, nature maximising
    values = {True: [], False: []}
    for strategy in cartesian(*per_state):
        chain = _restricted(model, strategy)
        values[True].append(_oracle(chain, rc[list(strategy)], target, minimise=True))
        values[False].append(_oracle(chain, rc[list(strategy)], target, minimise=False))
    expected = {True: np.max(values[True], axis=0), False: np.min(values[False], axis=0)}
    for maximize, nature in ((True, "min"), (False, "max")):
        got = solve(Problem.reward(model, rewards, target, controller=Controller.of(maximize), nature=nature)).values
        assert np.array_equal(np.isinf(got), np.isinf(expected[maximize])), (maximize, got, expected[maximize])
        finite = np.isfinite(expected[maximize])
        assert np.allclose(got[finite], expected[maximize][finite], atol=1e-7), (maximize, got, expected[maximize])


def test_storm_engine_refusals_are_one_line_errors(capsys):
    from bmdp_mc import cli

    for model, prop, message in [
        (EXAMPLES / "end_component.drn", 'Rmin=? [F "target"]', "Storm cannot answer this query: We do not support computing upper reward bounds"),
        (ZERO, 'Rmin=? [F "goal"]', "not graph-preserving); use the native engine, or both (which compares C<=k)"),
    ]:
        assert cli.main(["check", str(model), prop, "--engine", "storm"]) == 2
        out, err = capsys.readouterr()
        assert out == "" and len(err.strip().splitlines()) == 1 and message in err
    by_storm = bmdp_mc.check(ROBOT, 'R{"steps"}min=? [F "home"]', constants={"eps": 0.1}, engine="storm")
    assert (by_storm.lower, by_storm.upper) == (pytest.approx(1.65, abs=1e-9), pytest.approx(1.4 + 0.2 / 0.7, abs=1e-9))


@pytest.mark.parametrize(
    "prop, lower, upper",
    [
        # X F: s0 is neither target nor home, so as for F (the PRISM suite's co-safe reward case, our model)
        ('R{"steps"}minmin=? [ X F ("target"|"home") ]', 1.2 + 0.2 * 1.25, None),
        ('R{"steps"}minmax=? [ X F ("target"|"home") ]', None, 1.2 + 0.2 / 0.7),
        # first the hazard s1 (go from s0: fuel 1/0.7), then home (go at s1: 1/(1 - p_self))
        ('R{"fuel"}min=? [ F ("hazard" & F "home") ]', 1 / 0.7 + 1.25, 2 / 0.7),
        ('R{"fuel"}max=? [ F ("hazard" & F "home") ]', np.inf, np.inf),  # jump at s0 may skip the hazard
    ],
)
def test_cosafe_ltl_rewards_through_the_product(prop, lower, upper):
    result = bmdp_mc.check(ROBOT, prop, constants={"eps": 0.1}, engine="both")
    assert result.property.kind == "ltl_reward" and result.product is not None
    if lower is not None:
        assert result.lower == pytest.approx(lower, abs=1e-8)
    if upper is not None:
        assert result.upper == pytest.approx(upper, abs=1e-8)
    if result.property.nature is not None:
        assert result.value == (result.lower if result.property.nature == "min" else result.upper)
    assert result.comparison == "unbounded" and result.agrees


def test_cosafe_reward_reads_the_prism_way():
    # PRISM reads X F "target"|"home" as X F ("target"|"home") (bmdp_mc's LTL: (X F "target") | "home"):
    # check takes PRISM's reading, as in PRISM's own verify/imdps/robot.prism.props
    bare = bmdp_mc.check(ROBOT, 'R{"steps"}minmin=? [ X F "target"|"home" ]', constants={"eps": 0.1})
    explicit = bmdp_mc.check(ROBOT, 'R{"steps"}minmin=? [ X (F ("target"|"home")) ]', constants={"eps": 0.1})
    assert (bare.lower, bare.upper) == (explicit.lower, explicit.upper)
