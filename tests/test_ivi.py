"""The native interval value iteration: hand-worked models, an independent oracle, attaining policies.

The oracle is written independently of the solver's code paths: it enumerates the vertices of every
choice's interval polytope ``{p : lo <= p <= hi, sum p = 1}`` and runs plain value iteration of the
resulting turn-based game (controller picks a choice, nature a vertex) from 0 for many iterations, with
no qualitative precomputation; from below this converges to the least fixed point, which is the value.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bmdp_mc import IMDP
from bmdp_mc.solvers import IVI, Controller, Problem, Solution, solve, solve_natures
from bmdp_mc.solvers import _kernels
from bmdp_mc.solvers._random import random_imdp

COMBOS = [(True, "min"), (True, "max"), (False, "min"), (False, "max")]


# ---------------------------------------------------------------------- the oracle
def polytope_vertices(lo, hi, dtype=None) -> np.ndarray:
    """Vertices of {lo <= p <= hi, sum p = 1}: all coordinates but one at a bound, the last one fills up
    (rounded to 14 digits to merge duplicates; with a ``dtype``, computed in it and not rounded)."""
    k = len(lo)
    lo, hi = np.asarray(lo, dtype=dtype), np.asarray(hi, dtype=dtype)
    found = set()
    for free in range(k):
        others = [i for i in range(k) if i != free]
        for bits in itertools.product((0, 1), repeat=k - 1):
            p = np.zeros(k, dtype=lo.dtype)
            for i, b in zip(others, bits):
                p[i] = hi[i] if b else lo[i]
            p[free] = 1 - sum(p[i] for i in others)
            if lo[free] - 1e-12 <= p[free] <= hi[free] + 1e-12:
                found.add(tuple(p) if dtype is not None else tuple(round(float(x), 14) for x in p))
    assert found, "empty polytope"
    return np.array(sorted(found), dtype=dtype)


def oracle_values(model: IMDP, target, *, constraint=None, maximize=True, nature="min", steps=None,
                  max_iterations=200_000) -> np.ndarray:
    """Game value iteration over polytope vertices, from 0 (target 1, non-constraint states 0)."""
    n = model.num_states
    constraint = np.ones(n, dtype=bool) if constraint is None else constraint
    rows, vertex_choice, choice_state = [], [], []
    for s in range(n):
        for c in range(model.choice_offsets[s], model.choice_offsets[s + 1]):
            b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
            succ = model.successors[b0:b1]
            for p in polytope_vertices(model.lower[b0:b1], model.upper[b0:b1]):
                row = np.zeros(n)
                row[succ] = p
                rows.append(row)
                vertex_choice.append(c)
            choice_state.append(s)
    Q = np.array(rows)
    vc = np.array(vertex_choice)
    vstart = np.flatnonzero(np.r_[True, vc[1:] != vc[:-1]])
    cstart = model.choice_offsets[:-1]
    nat = np.maximum.reduceat if nature == "max" else np.minimum.reduceat
    ctl = np.maximum.reduceat if maximize else np.minimum.reduceat
    free = constraint & ~target
    v = target.astype(float)
    for it in range(max_iterations if steps is None else steps):
        new = ctl(nat(Q @ v, vstart), cstart)
        new = np.where(free, new, v)
        done = np.max(np.abs(new - v)) < 1e-15
        v = new
        if steps is None and done:
            break
    return v


def long_double_values(model: IMDP, target, *, maximize=True, nature="min", max_iterations=100_000) -> np.ndarray:
    """The game value iteration of :func:`oracle_values` in long double (about 1e-19 per operation instead of
    1e-16), from 0 until an iteration changes nothing: a reference for brackets of 1e-13, which double
    precision's rounding, added up along slowly mixing paths, can miss by that much."""
    import scipy.sparse as sp

    n = model.num_states
    rows, cols, data, vertex_choice = [], [], [], []
    for c in range(model.num_choices):
        b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
        for p in polytope_vertices(model.lower[b0:b1], model.upper[b0:b1], dtype=np.longdouble):
            rows += [len(vertex_choice)] * (b1 - b0)
            cols += list(model.successors[b0:b1])
            data += list(p)
            vertex_choice.append(c)
    Q = sp.csr_matrix((np.array(data, dtype=np.longdouble), (rows, cols)), shape=(len(vertex_choice), n))
    vc = np.array(vertex_choice)
    vstart = np.flatnonzero(np.r_[True, vc[1:] != vc[:-1]])
    nat = np.maximum.reduceat if nature == "max" else np.minimum.reduceat
    ctl = np.maximum.reduceat if maximize else np.minimum.reduceat
    v = target.astype(np.longdouble)
    for _ in range(max_iterations):
        new = np.where(target, v, ctl(nat(Q @ v, vstart), model.choice_offsets[:-1]))
        if np.array_equal(new, v):
            return v
        v = new
    raise AssertionError("the long-double reference did not reach its fixed point")


def choice_value(model: IMDP, c: int, v: np.ndarray, nature: str) -> float:
    """Nature's optimum of ``p . v`` at choice ``c`` over the polytope's vertices."""
    b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
    vals = polytope_vertices(model.lower[b0:b1], model.upper[b0:b1]) @ v[model.successors[b0:b1]]
    return float(vals.max() if nature == "max" else vals.min())


def fix_policy(model: IMDP, policy: np.ndarray) -> IMDP:
    """The interval Markov chain of a memoryless policy (local choice index per state)."""
    d = model.to_dict()
    fixed = {s: dict([list(d[s].items())[int(policy[s])]]) for s in range(model.num_states)}
    return IMDP.from_dict(fixed, labels=model.labels, initial=model.initial)


def small_models(count: int, seed: int, **kw):
    rng = np.random.default_rng(seed)
    for i in range(count):
        n = int(rng.integers(3, 9))
        yield random_imdp(n, choices=2, successors=2, goal_fraction=0.15, trap_fraction=0.15,
                          zero_fraction=kw.get("zero_fraction", 0.4), width=0.9,
                          point_fraction=kw.get("point_fraction", 0.1), seed=rng)


# ---------------------------------------------------------------------- hand-worked models
def issue_example() -> IMDP:
    """``s0 -a-> {[0,0.6]: goal, [0.4,1]: s0}``, ``s0 -b-> {[0.3,0.5]: goal, [0.5,0.7]: trap}``."""
    return IMDP.from_dict(
        {
            0: {"a": {1: (0.0, 0.6), 0: (0.4, 1.0)}, "b": {1: (0.3, 0.5), 2: (0.5, 0.7)}},
            1: {"stay": {1: 1.0}},
            2: {"stay": {2: 1.0}},
        },
        labels={"goal": [1], "trap": [2]},
    )


def test_issue_example_zero_lower_bound():
    m = issue_example()
    goal = m.labels["goal"]
    # pessimistic Pmax: under a nature may give the goal nothing and loop at s0 forever (value 0), so b: 0.3
    low = solve(Problem.reach(m, goal, nature="min"))
    assert low.values[0] == pytest.approx(0.3, abs=1e-12)
    assert low.policy[0] == 1 and low.converged
    # a ties with b in one Bellman step (0.3 + 0 vs 0.3) but as a policy it loops forever: value 0
    assert choice_value(m, 0, low.values, "min") == pytest.approx(0.3, abs=1e-12)
    assert oracle_values(fix_policy(m, np.array([0, 0, 0])), goal, nature="min")[0] == 0.0
    assert solve(Problem.reach(fix_policy(m, low.policy), goal, nature="min")).values[0] == pytest.approx(0.3)
    # optimistic Pmax: under a nature gives the goal mass >= some positive amount at every visit: 1
    high = solve(Problem.reach(m, goal, nature="max"))
    assert high.values[0] == 1.0 and high.policy[0] == 0
    # Pmin: nature max makes a reach the goal surely, b gives at most 0.5; nature min makes a loop: 0
    assert solve(Problem.reach(m, goal, controller="min", nature="max")).values[0] == pytest.approx(0.5, abs=1e-12)
    assert solve(Problem.reach(m, goal, controller="min", nature="min")).values[0] == 0.0
    # clamping 0 to a tiny epsilon changes the answer qualitatively (what the exact treatment avoids)
    clamped = m.replace(lower=np.where(m.lower == 0, 1e-9, m.lower))
    assert solve(Problem.reach(clamped, goal, nature="min")).values[0] == pytest.approx(1.0, abs=1e-6)


def test_issue_example_bounded():
    m = issue_example()
    goal = m.labels["goal"]
    # nature max under a: goal gets 0.6 each step: 1 - 0.4^k
    for k in (0, 1, 2, 5):
        v = solve(Problem.reach(m, goal, steps=k, nature="max")).values[0]
        assert v == pytest.approx(1 - 0.4**k if k else 0.0, abs=1e-12)
    assert solve(Problem.reach(m, goal, steps=4, nature="min")).values[0] == pytest.approx(0.3, abs=1e-12)


def test_solution_type_and_solve_interval():
    m = issue_example()
    low, high = solve_natures(Problem.reach(m, m.labels["goal"]))
    assert isinstance(low, Solution)
    assert low.values.dtype == np.float64 and low.policy.dtype == np.int64
    assert low.values.shape == (3,) and low.policy.shape == (3,)
    assert (low.values <= high.values).all()
    assert low.values[0] == pytest.approx(0.3) and high.values[0] == 1.0
    assert low.seconds >= 0 and low.iterations >= 0


def tie_models():
    """Models where the first maximiser of the choice values (naive argmax) loops forever."""
    # value 1 tie: 'stay' is a self-loop, 'go' reaches the goal
    yield IMDP.from_dict({0: {"stay": {0: 1.0}, "go": {1: 1.0}}, 1: {"g": {1: 1.0}}}, labels={"goal": [1]}), 1.0
    # tie inside an end component at 0.5
    yield IMDP.from_dict(
        {0: {"stay": {0: 1.0}, "try": {1: 0.5, 2: 0.5}}, 1: {"g": {1: 1.0}}, 2: {"t": {2: 1.0}}}, labels={"goal": [1]}
    ), 0.5
    # a two-state end component with intervals: 0 <-> 1, exit from 1 only
    yield IMDP.from_dict(
        {
            0: {"right": {1: (0.2, 1.0), 0: (0.0, 0.8)}, "wait": {0: 1.0}},
            1: {"left": {0: 1.0}, "exit": {2: (0.5, 0.7), 3: (0.3, 0.5)}},
            2: {"g": {2: 1.0}},
            3: {"t": {3: 1.0}},
        },
        labels={"goal": [2]},
    ), None


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("nature", ["min", "max"])
def test_policy_attains_where_naive_argmax_loops(index, nature):
    model, expected = list(tie_models())[index]
    goal = model.labels["goal"]
    sol = solve(Problem.reach(model, goal, nature=nature), IVI(precision=1e-14, relative=False))
    if expected is not None:
        assert sol.values[0] == pytest.approx(expected, abs=1e-12)
    # the naive policy: the first choice whose one-step value equals the state's value
    naive = np.array([
        next(c for c in range(model.choice_offsets[s + 1] - model.choice_offsets[s])
             if choice_value(model, model.choice_offsets[s] + c, sol.values, nature) >= sol.values[s] - 1e-12)
        for s in range(model.num_states)
    ])
    naive_value = oracle_values(fix_policy(model, naive), goal, nature=nature)[0]
    assert naive_value < sol.values[0] - 0.1  # the first choice loops
    attained = oracle_values(fix_policy(model, sol.policy), goal, nature=nature)[0]
    assert attained == pytest.approx(sol.values[0], abs=1e-9)
    again = solve(Problem.reach(fix_policy(model, sol.policy), goal, nature=nature),
                  IVI(precision=1e-14, relative=False))
    assert again.values[0] == pytest.approx(sol.values[0], abs=1e-9)


def test_until_semantics():
    # 0 -> 1 -> goal(3), 0 -> 2 -> goal; state 2 is outside the constraint
    m = IMDP.from_dict(
        {
            0: {"a": {1: (0.2, 0.6), 2: (0.4, 0.8)}},
            1: {"a": {3: (0.5, 0.5), 4: (0.5, 0.5)}},
            2: {"a": {3: 1.0}},
            3: {"a": {3: 1.0}},
            4: {"a": {4: 1.0}},
        },
        labels={"goal": [3], "c": [0, 1]},
    )
    goal, c = m.labels["goal"], m.labels["c"]
    assert solve(Problem.reach(m, goal)).values[0] == pytest.approx(0.6 * 0.5 + 0.4, abs=1e-12)
    assert solve(Problem.reach(m, goal, constraint=c)).values[0] == pytest.approx(0.2 * 0.5, abs=1e-12)
    assert solve(Problem.reach(m, goal, constraint=c, nature="max")).values[0] == pytest.approx(0.3, abs=1e-12)
    assert solve(Problem.reach(m, goal, constraint=c, steps=1)).values[0] == 0.0
    assert solve(Problem.reach(m, goal, constraint=c, steps=2)).values[0] == pytest.approx(0.1, abs=1e-12)
    # target states count even outside the constraint
    assert solve(Problem.reach(m, goal, constraint=np.zeros(5, dtype=bool))).values.tolist() == [0, 0, 0, 1, 0]


def test_point_mdp_matches_linear_solve():
    # a plain MDP with one choice per state: values solve (I - P) x = b on the transient states
    m = random_imdp(30, choices=1, successors=3, exits=0.3, seed=4, point_fraction=1.0)
    goal = m.labels["goal"]
    sol = solve(Problem.reach(m, goal), IVI(precision=1e-14, relative=False))
    n = m.num_states
    P = np.zeros((n, n))
    for c in range(m.num_choices):
        s = c  # one choice per state
        b0, b1 = m.branch_offsets[c], m.branch_offsets[c + 1]
        P[s, m.successors[b0:b1]] = m.lower[b0:b1]
    absorbing = m.labels["goal"] | m.labels["trap"]
    T = ~absorbing
    x = np.linalg.solve(np.eye(T.sum()) - P[np.ix_(T, T)], P[np.ix_(T, goal)].sum(axis=1))
    assert np.abs(sol.values[T] - x).max() < 1e-9


# ---------------------------------------------------------------------- oracle comparisons
@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_unbounded_against_vertex_oracle(maximize, nature):
    for m in small_models(25, seed=11 + maximize + 2 * (nature == "max")):
        goal = m.labels["goal"]
        sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature),
                    IVI(precision=1e-13, relative=False))
        ref = oracle_values(m, goal, maximize=maximize, nature=nature)
        assert np.abs(sol.values - ref).max() < 1e-6, (m.to_dict(), sol.values, ref)
        assert sol.converged


@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_until_and_bounded_against_vertex_oracle(maximize, nature):
    rng = np.random.default_rng(5)
    for m in small_models(15, seed=21 + maximize + 2 * (nature == "max")):
        goal = m.labels["goal"]
        c = rng.random(m.num_states) < 0.7
        sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), constraint=c, nature=nature),
                    IVI(precision=1e-13, relative=False))
        ref = oracle_values(m, goal, constraint=c, maximize=maximize, nature=nature)
        assert np.abs(sol.values - ref).max() < 1e-6
        for k in (1, 3, 8):
            problem = Problem.reach(m, goal, controller=Controller.of(maximize), constraint=c, steps=k, nature=nature)
            sol = solve(problem)
            ref = oracle_values(m, goal, constraint=c, steps=k, maximize=maximize, nature=nature)
            assert np.abs(sol.values - ref).max() < 1e-12
            assert sol.iterations <= k


@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_policies_attain_the_value(maximize, nature):
    for m in small_models(20, seed=31 + maximize + 2 * (nature == "max"), zero_fraction=0.5):
        goal = m.labels["goal"]
        sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature),
                    IVI(precision=1e-13, relative=False))
        assert ((sol.policy >= 0) & (sol.policy < np.diff(m.choice_offsets))).all()
        attained = oracle_values(fix_policy(m, sol.policy), goal, maximize=maximize, nature=nature)
        assert np.abs(attained - sol.values).max() < 1e-6, (m.to_dict(), sol.policy, sol.values, attained)


def test_end_components_with_many_ties():
    # a ring of states with [0,1] intervals: each can stay, go on, or try an exit with probability 1/2
    n = 12
    d = {}
    for s in range(n):
        d[s] = {"next": {(s + 1) % n: (0.0, 1.0), s: (0.0, 1.0)}, "stay": {s: 1.0}}
        if s % 4 == 3:
            d[s]["exit"] = {n: (0.4, 0.6), n + 1: (0.4, 0.6)}
    d[n] = {"g": {n: 1.0}}
    d[n + 1] = {"t": {n + 1: 1.0}}
    m = IMDP.from_dict(d, labels={"goal": [n]})
    goal = m.labels["goal"]
    for nature, expected in (("min", 0.4), ("max", 0.6)):
        sol = solve(Problem.reach(m, goal, nature=nature))
        ring = sol.values[:n]
        # nature min can stall every move along the ring ('next' may put all mass on the state itself):
        # only the exit states get 0.4; nature max moves along, so the whole ring gets 0.6
        if nature == "min":
            assert np.allclose(ring[3::4], expected) and np.allclose(np.delete(ring, np.s_[3::4]), 0.0)
        else:
            assert np.allclose(ring, expected)
        attained = oracle_values(fix_policy(m, sol.policy), goal, nature=nature)
        assert np.abs(attained - sol.values).max() < 1e-9


def test_numpy_and_compiled_paths_agree(monkeypatch):
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled): only the numpy path exists")
    models = list(small_models(6, seed=41)) + [random_imdp(300, choices=3, successors=3, exits=0.3,
                                                           zero_fraction=0.2, seed=3)]
    results = []
    for compiled in (True, False):  # compiled kernels for every model, then for none
        monkeypatch.setattr(_kernels, "for_size", (lambda t: _kernels.compiled()) if compiled else (lambda t: None))
        out = []
        for m in models:
            goal = m.labels["goal"]
            for maximize, nature in COMBOS:
                for steps in (None, 7):
                    s = solve(Problem.reach(m, goal, controller=Controller.of(maximize), steps=steps, nature=nature),
                              IVI(precision=1e-12, relative=False))
                    out.append((s.values, s.policy))
                    if steps is None and m.num_states < 20:
                        attained = oracle_values(fix_policy(m, s.policy), goal, maximize=maximize, nature=nature)
                        assert np.abs(attained - s.values).max() < 1e-6
        results.append(out)
    for (va, pa), (vb, pb) in zip(*results):
        assert np.abs(va - vb).max() < 1e-9


@pytest.mark.parametrize("successors", [3, 20, 60])
def test_both_paths_agree_on_short_and_long_choices(successors):
    """Choices of few and of many branches (the compiled kernels sort those longer than ``INSERTION_MAX`` by a
    Shell sort, shorter ones by an insertion sort): both paths give the same values and the stored orders
    end sorted by value, for both natures and both directions of the controller."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled): only the numpy path exists")
    from bmdp_mc.solvers._bellman import Bellman

    assert (successors > _kernels.INSERTION_MAX) == (successors == 60)
    m = random_imdp(300, choices=2, successors=successors, exits=0.2, zero_fraction=0.3, seed=successors)
    goal = m.labels["goal"]
    for maximize, nature in COMBOS:
        problem = Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature)
        a, b = (solve(problem, IVI(precision=1e-12, relative=False, kernels=k)).values for k in ("numba", "numpy"))
        assert np.abs(a - b).max() < 1e-10
    v = np.random.default_rng(2).random(m.num_states)
    for nature_max in (False, True):
        bell = Bellman(m.num_states, m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper,
                       nature_max=nature_max, maximize=True, kernels=_kernels.compiled())
        q = bell.evaluate(v)
        keys = v[bell.succ_perm] * (-1.0 if nature_max else 1.0)
        inner = np.ones(len(keys) - 1, dtype=bool)
        inner[bell.bo[1:-1] - 1] = False
        assert np.all(keys[1:][inner] >= keys[:-1][inner])
        numpy = Bellman(m.num_states, m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper,
                        nature_max=nature_max, maximize=True)
        assert np.allclose(q, numpy.evaluate(v), rtol=0, atol=1e-12)


def test_a_compiled_operator_refuses_the_numpy_paths_methods():
    """The numpy path's order maintenance (``sort_choices``, ``sort_all``, ``refresh``, ``apply``) would move a
    compiled operator's successors without their bounds (it keeps no branch-order copies): refused."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled): only the numpy path exists")
    from bmdp_mc.solvers._bellman import Bellman

    m = random_imdp(50, choices=2, successors=3, seed=1)
    bell = Bellman(m.num_states, m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper,
                   nature_max=False, maximize=True, kernels=_kernels.compiled())
    v = np.random.default_rng(0).random(m.num_states)
    for call in (lambda: bell.sort_choices(np.arange(bell.mf), v), lambda: bell.sort_all(v),
                 lambda: bell.refresh(v), lambda: bell.apply(v)):
        with pytest.raises(TypeError, match="numpy path"):
            call()
    assert bell.evaluate(v).shape == (bell.mf,)  # what a compiled operator is evaluated with


@pytest.mark.parametrize("nature_max", [False, True])
@pytest.mark.parametrize("maximize", [False, True])
def test_qualitative_sets_agree_on_both_paths(nature_max, maximize):
    """The value-positive and value-1 sets and the flagged-branch attractor: the compiled worklists (sums over
    the target scattered from its reverse index; value-1 rounds that check again only the choices into the
    states that left) give the numpy path's sets, and their witnesses are choices of their states."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled): only the numpy path exists")
    from bmdp_mc.solvers._graph import Graph

    peeled = 0
    for seed, exits in itertools.product(range(3), (0.0, 0.02)):
        m = random_imdp(400, choices=3, successors=3, exits=exits, zero_fraction=0.4, point_fraction=0.2,
                        goal_fraction=0.05, seed=seed)
        goal = m.labels["goal"]
        fast, slow = Graph(m, _kernels.compiled()), Graph(m, None)
        positive = fast.positive(goal, ~goal, maximize=maximize, nature_max=nature_max)
        assert np.array_equal(positive, slow.positive(goal, ~goal, maximize=maximize, nature_max=nature_max))
        one, witness = fast.almost_sure(goal, ~goal, positive, maximize=maximize, nature_max=nature_max)
        assert np.array_equal(one, slow.almost_sure(goal, ~goal, positive, maximize=maximize, nature_max=nature_max)[0])
        peeled += bool(goal.sum() < one.sum() < positive.sum())  # value-1 rounds that had something to peel
        flags = np.random.default_rng(seed).random(m.num_transitions) < 0.5
        X, w = fast.attractor(goal, ~goal, controller_exists=maximize, nature_max=nature_max, flags=flags)
        assert np.array_equal(X, slow.attractor(goal, ~goal, controller_exists=maximize, nature_max=nature_max,
                                                flags=flags)[0])
        for found, wit in ((one, witness), (X, w)):
            states = np.flatnonzero(wit >= 0)
            assert np.array_equal(fast.cs[wit[states]], states)
            if maximize:
                assert np.all(wit[found & ~goal] >= 0)
    assert peeled


@pytest.mark.parametrize("nature_max", [False, True])
def test_optimal_support_agrees_on_both_paths(nature_max):
    """The branches some distribution optimal for nature can give mass: the compiled kernel and the numpy
    path agree, on values with many ties (where nature may move mass freely within a run of equal values)."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled): only the numpy path exists")
    from bmdp_mc.solvers._bellman import Bellman

    m = random_imdp(2000, choices=3, successors=5, exits=0.1, zero_fraction=0.3, seed=9)
    v = np.round(np.random.default_rng(1).random(m.num_states), 1)  # ten distinct values: long runs of ties
    found = []
    for kernels in (_kernels.compiled(), None):
        bell = Bellman(m.num_states, m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper,
                       nature_max=nature_max, maximize=True, kernels=kernels)
        bell.evaluate(v)  # brings the stored orders up to date with v
        found.append(bell.optimal_support(v, tie=1e-12))
    assert found[0].any() and not found[0].all()
    assert np.array_equal(found[0], found[1])


def test_numpy_distributions_sum_to_one_on_large_models():
    """Nature's distribution per choice sums to 1 to the last bits in the numpy path, however many choices
    the model has (a prefix sum across all choices lost about eps times their number: 1e-13 at a thousand,
    which rounding then added up to 1e-13 errors in the values of slowly mixing models)."""
    from bmdp_mc.solvers._bellman import Bellman

    m = random_imdp(3000, choices=3, successors=4, exits=0.1, zero_fraction=0.3, seed=5)
    bell = Bellman(m.num_states, m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper,
                   nature_max=False, maximize=True, kernels=None)
    v = np.random.default_rng(0).random(m.num_states)
    bell.sort_all(v)
    mass = np.asarray(bell.P.sum(axis=1)).ravel()
    assert np.max(np.abs(mass - 1.0)) <= 4 * np.finfo(float).eps


def test_bad_arguments():
    m = issue_example()
    goal = m.labels["goal"]
    with pytest.raises(ValueError, match="nature"):
        solve(Problem.reach(m, goal, nature="robust"))
    with pytest.raises(ValueError, match="target"):
        solve(Problem.reach(m, np.array([0, 1, 0])))
    with pytest.raises(ValueError, match="constraint"):
        solve(Problem.reach(m, goal, constraint=np.ones(2, dtype=bool)))
    with pytest.raises(ValueError, match="steps"):
        solve(Problem.reach(m, goal, steps=-1))


def test_max_iterations_reports_not_converged():
    m = random_imdp(50, choices=2, successors=3, exits=0.05, seed=2)
    sol = solve(Problem.reach(m, m.labels["goal"]), IVI(max_iterations=2))
    assert not sol.converged and sol.iterations == 2


@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_certified_error_bound(maximize, nature):
    """The bracket contains the exact value and meets the precision asked for, absolute or relative."""
    for seed in range(3):
        m = random_imdp(400, choices=3, successors=2, exits=0.1, zero_fraction=0.3, seed=seed)
        goal = m.labels["goal"]
        exact = long_double_values(m, goal, maximize=maximize, nature=nature)
        for precision, relative in ((1e-4, False), (1e-6, False), (1e-3, True), (1e-6, True)):
            sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature),
                        IVI(precision=precision, relative=relative))
            assert sol.converged and (sol.precision, sol.relative) == (precision, relative)
            assert np.all(sol.below <= exact + 1e-13) and np.all(exact <= sol.above + 1e-13)
            err = np.abs(sol.values - exact)
            # the value is the midpoint (interval iteration) or the lower end (optimistic try) of the bracket
            at = np.array([sol.error_at(s) for s in range(m.num_states)])
            assert np.all(err <= at + 1e-13) and err.max() <= sol.error_bound + 1e-13
            allowed = precision * exact if relative else precision
            assert np.all(err <= allowed + 1e-13)
    for m in small_models(10, seed=51):
        goal = m.labels["goal"]
        sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature),
                    IVI(precision=1e-8, relative=False))
        ref = oracle_values(m, goal, maximize=maximize, nature=nature)
        assert sol.error_bound <= 1e-8
        assert np.all(np.abs(ref - sol.values) <= sol.error_bound + 1e-9)


def test_absolute_precision_is_a_certified_absolute_error():
    m = random_imdp(2000, choices=3, successors=2, exits=0.1, zero_fraction=0.3, seed=0)
    goal = m.labels["goal"]
    exact = solve(Problem.reach(m, goal), IVI(precision=1e-14, relative=False)).values
    sol = solve(Problem.reach(m, goal), IVI(precision=1e-6, relative=False))
    assert sol.converged and not sol.relative and sol.precision == 1e-6
    assert np.abs(exact - sol.values).max() <= 1e-6


def test_laws_on_random_models_with_zero_lower_bounds():
    """0 <= nature min <= nature max <= 1, Pmin <= Pmax, bounded values grow with k up to the unbounded one."""
    for seed in range(6):
        m = random_imdp(150, choices=3, successors=3, zero_fraction=0.3, exits=0.2 * (seed % 2), seed=seed)
        goal = m.labels["goal"]
        sols = {(mx, nat): solve(Problem.reach(m, goal, controller=Controller.of(mx), nature=nat),
                                 IVI(precision=1e-12, relative=False))
                for mx, nat in COMBOS}
        for mx in (True, False):
            low, high = sols[mx, "min"].values, sols[mx, "max"].values
            assert np.all((0 <= low) & (low <= high + 1e-12) & (high <= 1 + 1e-12))
        for nat in ("min", "max"):
            assert np.all(sols[False, nat].values <= sols[True, nat].values + 1e-12)
            previous = goal.astype(float)
            for k in (1, 2, 5, 20):
                bounded = solve(Problem.reach(m, goal, steps=k, nature=nat)).values
                assert np.all(previous <= bounded + 1e-12)
                assert np.all(bounded <= sols[True, nat].values + 1e-9)
                previous = bounded
        assert np.all(sols[True, "min"].values[goal] == 1.0)


@pytest.mark.parametrize("nature", ["min", "max"])
def test_tiny_branches_are_not_rounded_away(nature):
    """A goal branch of probability 1e-9 (the model's sum tolerance) still counts: on a point model both
    natures give g / (g + f), never upper 0 with lower > 0."""
    g, f = 1e-9, 5e-5
    model = IMDP.from_dict(
        {0: {"a": {0: 1.0 - g - f, 1: g, 2: f}}, 1: {"stay": {1: 1.0}}, 2: {"stay": {2: 1.0}}}, labels={"goal": [1]}
    )
    sol = solve(Problem.reach(model, model.labels["goal"], nature=nature), IVI(precision=1e-4))
    assert sol.values[0] > 0.0
    assert sol.values[0] == pytest.approx(g / (g + f), rel=1e-3)


@pytest.mark.parametrize("order", [("worse", "better"), ("better", "worse")])
def test_policy_separates_values_far_below_the_tolerance(order):
    """Choice values of 1e-50 and 2e-50 (pessimistic values of fine abstractions are that small) still
    order the choices: the policy takes the better one, whatever the choice order."""
    goal = {"worse": 1e-50, "better": 2e-50}
    model = IMDP.from_dict(
        {0: {a: {1: goal[a], 2: 1.0 - goal[a]} for a in order}, 1: {"stay": {1: 1.0}}, 2: {"stay": {2: 1.0}}},
        labels={"goal": [1]},
    )
    for nature in ("min", "max"):
        sol = solve(Problem.reach(model, model.labels["goal"], nature=nature))
        assert model.choice_names(0)[sol.policy[0]] == "better"
        assert sol.values[0] == pytest.approx(2e-50, rel=1e-9)


# ---------------------------------------------------------------------- one-sided solves, the optimistic try
@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_below_only_is_a_sound_lower_bound(maximize, nature):
    """``certify="below"``: the values never exceed the exact ones, stop within the change threshold of
    them, and ``error_bound`` is finite only with an upper end that holds."""
    for seed in range(3):
        m = random_imdp(400, choices=3, successors=2, exits=0.1, zero_fraction=0.3, seed=seed)
        goal = m.labels["goal"]
        exact = long_double_values(m, goal, maximize=maximize, nature=nature)
        sol = solve(Problem.reach(m, goal, controller=Controller.of(maximize), nature=nature), IVI(certify="below"))
        assert sol.converged and np.array_equal(sol.values, sol.below)
        assert np.all(sol.values <= exact + 1e-15)
        assert np.all(exact - sol.values <= 1e-6 * exact + 1e-15)  # far inside: the threshold is 1e-10
        assert np.all(exact <= sol.above + 1e-15)
        if sol.error_bound < np.inf:
            assert np.all(sol.above - sol.below <= sol.error_bound) and sol.error_bound <= 1e-6
        else:
            assert np.all(sol.above[(sol.below > 0) & (sol.below < 1)] == 1.0)


def test_below_only_certificates(monkeypatch):
    """A value of 1e-16 approached by 0.2 % per sweep, beside a value of 0.5 that one sweep decides: the
    change threshold, relative to the largest value, stops the lower vector far short of 1e-16 (sound,
    outside the precision). The greedy pair's exact value certifies an upper end that covers the gap;
    without it (too large for the factorisation) no upper end is claimed: ``inf``. ``certify="both"``
    certifies the value."""
    from bmdp_mc.solvers import _certify

    model = IMDP.from_dict(
        {0: {"go": {0: 1 - 2e-3, 1: 1e-3, 3: 1e-3}}, 1: {"go": {3: 1 - 2e-16, 4: 2e-16}},
         2: {"go": {3: 0.5, 4: 0.5}}, 3: {"stay": {3: 1.0}}, 4: {"stay": {4: 1.0}}},
        labels={"goal": [4]},
    )
    exact = 1e-16  # 0.5 * 2e-16
    low = solve(Problem.reach(model, model.labels["goal"]), IVI(certify="below"))
    assert low.converged and low.values[2] == 0.5 and low.values[0] < exact * 0.1
    assert low.above[0] >= exact * (1 - 1e-12) and low.error_at(0) >= exact - low.values[0]
    assert low.error_bound < 1e-12
    monkeypatch.setattr(_certify, "PAIR_MAX_TRANSITIONS", 0)
    bare = solve(Problem.reach(model, model.labels["goal"]), IVI(certify="below"))
    assert np.array_equal(bare.values, low.values)
    assert bare.error_bound == np.inf and bare.error_at(0) == np.inf and bare.above[0] == 1.0
    both = solve(Problem.reach(model, model.labels["goal"]))
    assert both.converged and abs(both.values[0] - exact) <= 1e-6 * exact * (1 + 1e-9)
    assert low.values[0] <= both.below[0]


def test_pair_certificate_on_a_slowly_mixing_chain():
    """A retry loop left with probability 1e-4 per step (half toward the goal): value iteration from below
    needs some 10^5 sweeps, the greedy pair's exact value certifies the value after the optimistic try's
    sweeps, to about 1e-13 (no end component: both ends from the pair), well inside 1e-9 relative."""
    model = IMDP.from_dict(
        {0: {"retry": {0: (1 - 2e-4, 1 - 1e-4), 1: (5e-5, 1e-4), 2: (5e-5, 1e-4)}},
         1: {"stay": {1: 1.0}}, 2: {"stay": {2: 1.0}}},
        labels={"goal": [1]},
    )
    for nature, exact in (("min", 1 / 3), ("max", 2 / 3)):
        sol = solve(Problem.reach(model, model.labels["goal"], nature=nature), IVI(precision=1e-9))
        assert sol.converged and sol.iterations <= 300
        assert sol.below[0] <= exact <= sol.above[0] and sol.error_bound <= 1e-11
        assert abs(sol.values[0] - exact) <= 1e-9 * exact


def test_certify_is_checked():
    m = issue_example()
    with pytest.raises(ValueError, match="certify"):
        solve(Problem.reach(m, m.labels["goal"]), IVI(certify="above"))


def test_optimistic_try_reports_the_lower_end_and_its_width():
    """Where the optimistic try certifies the bracket, the value is its lower end and ``error_bound`` the
    widest bracket, within the precision; hand-worked: 0.3 exactly (one Bellman step decides it)."""
    m = issue_example()
    sol = solve(Problem.reach(m, m.labels["goal"], nature="min"))
    assert sol.values[0] == 0.3 and sol.below[0] == 0.3
    assert 0.0 < sol.above[0] - 0.3 <= 1e-6 * 0.3 and sol.error_at(0) == sol.above[0] - 0.3
    tried = 0
    for seed in range(3):
        m = random_imdp(300, choices=3, successors=2, exits=0.2, seed=seed)
        sol = solve(Problem.reach(m, m.labels["goal"]))
        assert sol.converged
        if not np.array_equal(sol.values, sol.below):  # interval iteration: the midpoint
            assert np.all(sol.values - sol.below == pytest.approx(sol.above - sol.values, rel=1e-9, abs=1e-15))
            continue
        tried += 1
        assert sol.error_bound == np.max(sol.above - sol.below)
        # the raise is 1e-6 of the value at most; below + raise - below is exact to eps / 1e-6 of it
        assert np.all(sol.above - sol.below <= 1e-6 * sol.below * (1 + 1e-9))
    assert tried >= 1


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
def test_bounded_stops_at_a_fixed_point_of_the_sweeps(kernels):
    """``F<=k`` stops early once a sweep changes nothing, with exactly the values of all k sweeps."""
    if kernels == "numba" and not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    m = issue_example()
    goal = m.labels["goal"]
    # nature maximising: a then gives the goal 0.6 per step, 1 - 0.4^k, which reaches 1.0 in floating point
    short = solve(Problem.reach(m, goal, steps=3, nature="max"), IVI(kernels=kernels))
    assert short.iterations == 3 and short.values[0] == pytest.approx(1 - 0.4**3, abs=1e-15)
    long = solve(Problem.reach(m, goal, steps=10**6, nature="max"), IVI(kernels=kernels))
    assert long.iterations < 100 and long.values[0] == 1.0
    again = solve(Problem.reach(m, goal, steps=long.iterations - 1, nature="max"), IVI(kernels=kernels))
    assert np.array_equal(long.values, again.values)  # the last sweep changed nothing
    assert np.array_equal(long.values, oracle_values(m, goal, steps=200, nature="max"))
    big = random_imdp(40, choices=2, successors=3, exits=0.3, seed=4)
    goal = big.labels["goal"]
    sol = solve(Problem.reach(big, goal, steps=5000), IVI(kernels=kernels))
    assert 20 < sol.iterations < 5000
    assert np.allclose(sol.values, oracle_values(big, goal, steps=sol.iterations), rtol=1e-12, atol=1e-15)
    early = solve(Problem.reach(big, goal, steps=20), IVI(kernels=kernels))
    assert early.iterations == 20
    assert np.allclose(early.values, oracle_values(big, goal, steps=20), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
@pytest.mark.parametrize("maximize,nature", COMBOS)
def test_next_is_one_step_over_the_polytope_vertices(kernels, maximize, nature):
    """``X target``: one Bellman step from the target's indicator at every state (target states included),
    the same in both kernel paths as over the intervals' vertices (the compiled path once sorted its
    branch positions without their bounds and gave values off by up to 1)."""
    if kernels == "numba" and not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    m = random_imdp(60, choices=3, successors=4, exits=0.05, zero_fraction=0.3, seed=5)
    target = np.random.default_rng(1).random(m.num_states) < 0.4
    values = solve(Problem.next(m, target, controller="max" if maximize else "min", nature=nature),
                   IVI(kernels=kernels)).values
    nat = max if nature == "max" else min
    ctl = max if maximize else min
    expected = np.array([
        ctl(nat(float(p @ target[m.successors[m.branch_offsets[c]:m.branch_offsets[c + 1]]])
                for p in polytope_vertices(m.lower[m.branch_offsets[c]:m.branch_offsets[c + 1]],
                                           m.upper[m.branch_offsets[c]:m.branch_offsets[c + 1]]))
            for c in range(m.choice_offsets[s], m.choice_offsets[s + 1]))
        for s in range(m.num_states)])
    assert np.allclose(values, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("nature", ["min", "max"])
def test_bounded_solve_equals_full_sweeps(nature):
    """The compiled step-bounded solve, stopped early once a sweep changes nothing, has the values of all
    the Jacobi sweeps of the same operator, to the bit."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    from bmdp_mc.solvers._graph import Graph
    from bmdp_mc.solvers.ivi import _restrict

    m = random_imdp(500, choices=3, successors=3, exits=0.05, zero_fraction=0.3, seed=9)
    goal = m.labels["goal"]
    kern = _kernels.compiled()
    graph = Graph(m, kern)
    positive = graph.positive(goal, ~goal, maximize=True, nature_max=nature == "max")
    F = np.flatnonzero(positive & ~goal)
    for steps in (1, 7, 60, 400):
        sol = solve(Problem.reach(m, goal, steps=steps, nature=nature), IVI(kernels="numba"))
        bell = _restrict(m, graph, F, nature_max=nature == "max", maximize=True, kernels=kern)
        v, out, q = goal.astype(float), np.empty(len(F)), np.zeros(bell.mf)
        for _ in range(steps):
            kern.sweep(F, bell.co, bell.bo, *bell._sorted_arrays(), bell.rem, v, out, q, True, nature == "max")
            v[F] = out
        assert np.array_equal(sol.values, np.clip(v, 0.0, 1.0))
    assert sol.iterations < 400  # the last one stopped early: a sweep changed nothing


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
@pytest.mark.parametrize("nature", ["min", "max"])
def test_bounded_from_below_stops_settled_with_lower_bounds(kernels, nature):
    """``F<=k`` with ``certify="below"`` stops once no value moves by more than the threshold: its values
    are exactly the values of the steps it did, so below the k-step values at every state (and close to
    them), and its error is not claimed; all k sweeps done (k small), it is the exact value, certified."""
    if kernels == "numba" and not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    m = random_imdp(500, choices=3, successors=3, exits=0.02, zero_fraction=0.3, seed=9)
    goal = m.labels["goal"]
    problem = Problem.reach(m, goal, steps=5000, nature=nature)
    exact = solve(problem, IVI(kernels=kernels))
    early = solve(problem, IVI(kernels=kernels, certify="below", precision=1e-4))
    assert early.iterations < exact.iterations
    assert np.all(early.values <= exact.values)
    assert np.array_equal(early.values, solve(problem.replace(steps=early.iterations), IVI(kernels=kernels)).values)
    assert 0 < float(np.max(exact.values - early.values)) <= 1e-6
    assert early.error_bound == np.inf and np.all(early.above >= exact.values)
    short = solve(problem.replace(steps=5), IVI(kernels=kernels, certify="below"))
    assert short.iterations == 5 and short.error_bound == 0.0
    assert np.array_equal(short.values, solve(problem.replace(steps=5), IVI(kernels=kernels)).values)


@pytest.mark.parametrize("nature", ["min", "max"])
def test_block_sweeps_agree_and_do_not_depend_on_threads(nature):
    """On models past :data:`~bmdp_mc.solvers._kernels.PARALLEL_STATES` free states the compiled sweeps run
    in blocks at once: their certified values agree with the numpy path's within both precisions, and are
    bitwise the same on one thread as on several (the blocks are fixed, not the threads)."""
    if not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    import numba

    m = random_imdp(3 * _kernels.PARALLEL_STATES // 2, choices=2, successors=3, exits=0.5, zero_fraction=0.3,
                    seed=11)
    goal = m.labels["goal"]
    problem = Problem.reach(m, goal, nature=nature)
    free = problem.model.num_states - int(goal.sum())
    assert free >= _kernels.PARALLEL_STATES
    blocked = solve(problem, IVI(kernels="numba"))
    plain = solve(problem, IVI(kernels="numpy"))
    assert blocked.converged and plain.converged
    assert np.all(np.abs(blocked.values - plain.values) <= 2.5e-6 * np.maximum(plain.values, 1e-300) + 1e-300)
    below = solve(problem, IVI(kernels="numba", certify="below"))
    assert np.all(below.values <= plain.above * (1 + 1e-12))
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = solve(problem, IVI(kernels="numba"))
        single_below = solve(problem, IVI(kernels="numba", certify="below"))
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(single.values, blocked.values) and np.array_equal(single.policy, blocked.policy)
    assert np.array_equal(single_below.values, below.values)
