"""The product solved: native reachability of ``accept`` against Storm (its own LTL on point MDPs, its
reachability on the interval product), and the semantics of the paper's Fig. 2 task."""

from __future__ import annotations

import numpy as np
import pytest

from bmdp_mc.imdp import IMDP
from bmdp_mc.checking import check_model
from bmdp_mc.product import build_product, product_for_formula
from bmdp_mc.solvers import FALLBACK_STEPS, Controller, Problem, Storm, compare, solve, solve_natures

from test_product import FIG2, FIG2_TEXT, Z0, Z_FAIL, random_formula, random_imdp

stormpy = pytest.importorskip("stormpy")


def storm_point_mdp(model: IMDP):
    """A point IMDP as an ordinary (float) stormpy MDP with its state labels and ``init``."""
    import stormpy.datastructures as sd
    import stormpy.models as sm

    assert model.is_point
    n = model.num_states
    builder = sd.SparseMatrixBuilder[float](
        rows=model.num_choices, columns=n, entries=model.num_transitions,
        force_dimensions=True, has_custom_row_grouping=True, row_groups=n,
    )
    builder.add_next_values(
        model.branch_choice.tolist(), model.successors.tolist(), model.lower.tolist(), model.choice_offsets[:-1].tolist()
    )
    labeling = sm.StateLabeling(n)
    initial = np.zeros(n, dtype=bool)
    initial[model.initial] = True
    for name, mask in {**model.labels, "init": initial}.items():
        labeling.add_label(name)
        labeling.set_states(name, sd.BitVector(n, np.flatnonzero(mask).tolist()))
    return sm.SparseMdp[float](sm.SparseModelComponents[float](transition_matrix=builder.build(), state_labeling=labeling))


def reachable_part(model: IMDP) -> IMDP:
    """The sub-model of the states reachable from the initial state, which becomes state 0.

    (Storm 2.0's LTL on an MDP with unreachable states fails: "Invalid item count of state labeling".)
    """
    choices = model.to_dict()
    order, seen = [model.initial], {model.initial}
    for s in order:
        for dist in choices[s].values():
            for t in dist:
                if t not in seen:
                    seen.add(t)
                    order.append(t)
    new = {s: i for i, s in enumerate(order)}
    kept = {new[s]: {a: {new[t]: b for t, b in d.items()} for a, d in choices[s].items()} for s in order}
    return IMDP.from_dict(kept, labels={k: v[order] for k, v in model.labels.items()}, initial=0)


def storm_ltl(model: IMDP, formula: str, *, maximize: bool) -> float:
    """Storm's own (Spot-based) LTL value of ``P{max|min}=? [formula]`` at the initial state of a point MDP."""
    model = reachable_part(model)
    prop = stormpy.parse_properties(f"P{'max' if maximize else 'min'}=? [{formula}]")[0]
    env = stormpy.Environment()
    minmax = env.solver().min_max()
    minmax.method = stormpy.developer.MinMaxMethod.VALUE_ITERATION
    minmax.precision = stormpy.Rational(1e-12)
    minmax.relative_termination_criterion = False
    result = stormpy.model_checking(storm_point_mdp(model), prop, environment=env)
    return float(result.get_value(model.initial))


def native_value(product, *, maximize: bool) -> float:
    sol = solve(Problem.reach(product.imdp, product.accepting, controller=Controller.of(maximize)))
    return float(sol.values[product.initial])


def test_fig2_point_mdps_equal_storm_ltl():
    nontrivial = 0
    for seed in range(20):
        model = random_imdp(np.random.default_rng(seed), 10, point=True, density=0.25, sinks=0.2)
        product = build_product(model, FIG2)
        for maximize in (True, False):
            ours, storm = native_value(product, maximize=maximize), storm_ltl(model, FIG2_TEXT, maximize=maximize)
            assert abs(ours - storm) <= 1e-6, (seed, maximize, ours, storm)
            nontrivial += 0.0 < storm < 1.0
    assert nontrivial >= 5  # the comparison is not only about 0s and 1s


def test_random_formulas_on_point_mdps_equal_storm_ltl():
    # through check: the property parser, the product (or the model itself for plain reachability), the solver
    rng = np.random.default_rng(5)
    nontrivial = 0
    for case in range(30):
        formula = random_formula(rng)
        if rng.random() < 0.5:
            formula = f"F ({formula})"
        model = random_imdp(rng, 10, point=True, density=0.3, sinks=0.2)
        for maximize in (True, False):
            result = check_model(model, f"P{'max' if maximize else 'min'}=? [{formula}]")
            storm = storm_ltl(model, formula, maximize=maximize)
            assert abs(result.lower - storm) <= 1e-6 and abs(result.upper - storm) <= 1e-6, (case, formula, maximize)
            nontrivial += 0.0 < storm < 1.0
    assert nontrivial >= 8


@pytest.mark.parametrize("seed", range(15))
@pytest.mark.parametrize("maximize", [True, False])
def test_interval_product_equals_storm_on_product(seed, maximize):
    rng = np.random.default_rng(100 + seed)
    model = random_imdp(rng, 12, density=0.25, sinks=0.15)
    product = build_product(model, FIG2) if seed % 2 else product_for_formula(model, f"F ({random_formula(rng)})")
    problem = Problem.reach(product.imdp, product.accepting, controller=Controller.of(maximize))
    low, high = solve_natures(problem)
    storm_low, storm_high = (s.values for s in solve_natures(problem, Storm()))
    assert np.max(np.abs(low.values - storm_low)) <= 1e-6
    assert np.max(np.abs(high.values - storm_high)) <= 1e-6
    assert np.all(low.values <= high.values + 1e-12)


def test_interval_products_with_zero_lower_bounds_cross_check():

    bounded = 0
    for seed in range(10):
        model = random_imdp(np.random.default_rng(200 + seed), 12, density=0.25, sinks=0.15, zero_lower=True)
        product = build_product(model, FIG2)
        compared = compare(Problem.reach(product.imdp, product.accepting))
        preserving = product.imdp.is_graph_preserving
        assert compared.comparison == ("unbounded" if preserving else f"bounded k={FALLBACK_STEPS}")
        assert compared.max_abs_diff <= 1e-6, seed
        bounded += not preserving
    assert bounded >= 4


def fig2_model(fast_p3=True, slow=(0.8, 0.95)):
    """0 -fast-> 1 (p3) -> 2 (p1) -> 3 (p3, absorbing); 0 -slow-> 4 (p1) w.p. ``slow`` or 5 (trap); 4 -> 3."""
    return IMDP.from_dict(
        {
            0: {"fast": {1: 1.0}, "slow": {4: slow, 5: (1 - slow[1], 1 - slow[0])}},
            1: {"go": {2: 1.0}},
            2: {"go": {3: 1.0}},
            3: {"stay": {3: 1.0}},
            4: {"go": {3: 1.0}},
            5: {"stay": {5: 1.0}},
        },
        labels={"p1": [2, 4], "p2": [], "p3": [1, 3]},
    )


def test_fig2_visiting_p3_first_fails():
    product = build_product(fig2_model(), FIG2)
    low, high = solve_natures(Problem.reach(product.imdp, product.accepting))
    assert low.values[product.initial] == pytest.approx(0.8, abs=1e-9)
    assert high.values[product.initial] == pytest.approx(0.95, abs=1e-9)
    assert product.policy_table(low.policy)[0, Z0] == "slow"
    fast = product.index(1, Z_FAIL)  # p3 seen before p1|p2: the task has failed
    assert fast >= 0 and product.absorbing[fast] and not product.accepting[fast]
    pmin = solve(Problem.reach(product.imdp, product.accepting, controller="min"))
    assert pmin.values[product.initial] == 0.0
    assert product.policy_table(pmin.policy)[0, Z0] == "fast"


def test_initial_state_satisfying_the_formula_has_value_one():
    model = IMDP.from_dict({0: {"go": {1: 1.0}}, 1: {"go": {1: 1.0}}}, labels={"p1": [0], "p2": [], "p3": [0]})
    product = build_product(model, FIG2)
    assert native_value(product, maximize=False) == 1.0
    assert storm_ltl(model, FIG2_TEXT, maximize=False) == 1.0
