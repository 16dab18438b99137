"""The Storm adapter: the in-memory build round trip, and native vs Storm on random interval MDPs."""

import numpy as np
import pytest

from bmdp_mc import IMDP
from bmdp_mc.checking import check_model
from bmdp_mc.io.stormpy_models import from_storm
from bmdp_mc.solvers import Controller, Problem, Storm, StormUnsupportedError, compare, solve, solve_natures
from bmdp_mc.solvers.storm import to_storm

pytest.importorskip("stormpy")


def random_model(seed: int, *, n: int = 30, zeros: float = 0.0) -> IMDP:
    """A random IMDP: 1-3 choices per state, 1-4 successors per choice, labels ``goal``, ``safe``, ``odd``.

    A tenth of the states (at least 4) are absorbing, half of them ``goal``, the others traps.

    Intervals contain a random distribution ``p``: ``[p u, min(1, p (1 + v))]``, ``u`` in [0.3, 1), ``v`` in
    [0, 1); a fraction ``zeros`` of the branches of choices with two or more successors get lower bound 0.
    """
    rng = np.random.default_rng(seed)
    choices = {}
    for s in range(n):
        choices[s] = {}
        for a in range(rng.integers(1, 4)):
            succ = rng.choice(n, size=rng.integers(1, 5), replace=False)
            p = rng.dirichlet(np.ones(len(succ)))
            lo = p * rng.uniform(0.3, 1.0, len(succ))
            hi = np.minimum(1.0, p * (1 + rng.random(len(succ))))
            if len(succ) == 1:
                lo[:], hi[:] = 1.0, 1.0
            else:
                lo[rng.random(len(succ)) < zeros] = 0.0
            choices[s][f"act{a}"] = {int(t): (float(l), float(h)) for t, l, h in zip(succ, lo, hi)}
    absorbing = rng.choice(n, size=max(4, n // 10), replace=False)
    goal = absorbing[: len(absorbing) // 2]
    for s in absorbing:  # absorbing goals and traps, so that values are not all 0 or 1
        choices[int(s)] = {"stay": {int(s): 1.0}}
    safe = rng.random(n) < 0.8
    return IMDP.from_dict(choices, labels={"goal": goal, "safe": safe, "odd": np.arange(n) % 2 == 1}, initial=int(rng.integers(n)))


def test_to_storm_round_trip():
    for seed in range(4):
        model = random_model(seed, zeros=0.3 * (seed % 2))
        smodel = to_storm(model)
        assert (smodel.nr_states, smodel.nr_choices, smodel.nr_transitions) == (
            model.num_states,
            model.num_choices,
            model.num_transitions,
        )
        back = from_storm(smodel)
        assert back.to_dict() == model.to_dict()
        assert back.initial == model.initial
        initial = np.zeros(model.num_states, dtype=bool)
        initial[model.initial] = True
        assert {k: v.tolist() for k, v in back.labels.items()} == {
            **{k: v.tolist() for k, v in model.labels.items()},
            "init": initial.tolist(),
        }


@pytest.mark.parametrize("seed, n", [(seed, 30) for seed in range(6)] + [(seed, 300) for seed in range(6, 8)])
@pytest.mark.parametrize("prop", ['Pmax=? [F "goal"]', 'Pmin=? [F "goal"]', 'Pmax=? ["safe" U "goal"]', 'Pmin=? ["safe" U "goal"]'])
def test_graph_preserving_random_models_agree_unbounded(seed, n, prop):
    model = random_model(seed, n=n)
    assert model.is_graph_preserving
    result = check_model(model, prop, engine="both")
    assert result.comparison == "unbounded"
    assert result.max_abs_diff <= 1e-6
    assert np.all(result.lower_values <= result.upper_values + 1e-9)
    assert result.storm_lower == pytest.approx(result.lower, abs=1e-6)
    assert result.storm_upper == pytest.approx(result.upper, abs=1e-6)


@pytest.mark.parametrize("seed, n", [(seed, 30) for seed in range(6)] + [(seed, 300) for seed in range(6, 8)])
@pytest.mark.parametrize("maximize", [True, False])
def test_zero_lower_bound_random_models_compare_bounded(seed, n, maximize):
    model = random_model(seed, n=n, zeros=0.4)
    assert not model.is_graph_preserving
    prop = f'P{"max" if maximize else "min"}=? ["safe" U "goal"]'
    result = check_model(model, prop, engine="both", precision=1e-12)
    assert result.comparison == "bounded k=100"
    assert result.max_abs_diff <= 1e-6
    # the values reported are the unbounded ones; the bounded ones compared cannot exceed them
    goal, safe = model.labels["goal"], model.labels["safe"]
    bounded = Problem.reach(model, goal, controller=Controller.of(maximize), constraint=safe, steps=100)
    low, high = solve_natures(bounded)
    assert result.storm_lower == pytest.approx(low.values[model.initial], abs=1e-6)
    assert np.all(low.values <= result.lower_values + 1e-9) and np.all(high.values <= result.upper_values + 1e-9)


def test_step_bounded_query_compares_its_own_bound():
    model = random_model(11, zeros=0.4)
    result = check_model(model, 'Pmax=? [F<=7 "goal"]', engine="both")
    assert result.comparison == "bounded k=7" and result.max_abs_diff <= 1e-6
    assert result.storm_lower == pytest.approx(result.lower, abs=1e-9)


def test_single_resolution_matches_both_and_policies_attain_storm_values():
    model = random_model(3)
    goal = model.labels["goal"]
    low, high = solve_natures(Problem.reach(model, goal), Storm())
    alone = solve(Problem.reach(model, goal, nature="max"), Storm())
    assert np.array_equal(alone.values, high.values) and np.array_equal(alone.policy, high.policy)
    # fixing Storm's pessimistic policy and solving again gives the same values
    keep = model.choice_offsets[:-1] + low.policy
    fixed = _restrict_to_choices(model, keep)
    native_fixed, _ = solve_natures(Problem.reach(fixed, goal))
    assert np.allclose(native_fixed.values, low.values, atol=1e-6)


def test_storm_policy_is_none_where_storm_cannot_extract_one():
    # "loop" is an end component; Storm has no scheduler extraction for Pmax on interval models with one.
    model = IMDP.from_dict(
        {0: {"loop": {0: 1.0}, "go": {0: (0.4, 0.5), 1: (0.5, 0.6), 2: (0.1, 0.2)}}, 1: {"s": {1: 1.0}}, 2: {"s": {2: 1.0}}},
        labels={"goal": [1]},
    )
    sol = solve(Problem.reach(model, model.labels["goal"], nature="min"), Storm())
    assert sol.values[0] == pytest.approx(0.5 / 0.6, abs=1e-9) and sol.policy is None  # goal 0.5, lose 0.1, stay 0.4
    sol = solve(Problem.reach(model, model.labels["goal"], controller="min"), Storm())
    assert sol.values[0] == 0.0 and sol.policy[0] == 0  # Pmin loops forever


def test_unbounded_without_graph_preservation_is_refused_not_clamped():
    model = random_model(5, zeros=0.4)
    with pytest.raises(StormUnsupportedError, match=r"\d+ transitions have lower bound 0 < upper bound"):
        solve(Problem.reach(model, model.labels["goal"]), Storm())
    sol = solve(Problem.reach(model, model.labels["goal"], steps=5), Storm())
    assert sol.policy is None and sol.values.shape == (model.num_states,)


def test_cross_check_reuses_given_native_values_only_for_the_query_itself():
    model = random_model(8, zeros=0.4)
    goal = model.labels["goal"]
    fake = (np.full(model.num_states, 2.0), np.full(model.num_states, 2.0))
    bounded = compare(Problem.reach(model, goal), given=fake)  # unbounded query, compared at k=100: fake is not used
    assert bounded.comparison == "bounded k=100" and bounded.max_abs_diff <= 1e-6
    unbounded = compare(Problem.reach(random_model(8), goal), given=fake)  # the query itself: fake is compared
    assert unbounded.comparison == "unbounded" and unbounded.max_abs_diff >= 1.0


def _restrict_to_choices(model: IMDP, keep: np.ndarray) -> IMDP:
    """The model with only the choices ``keep`` (one per state)."""
    starts, ends = model.branch_offsets[keep], model.branch_offsets[keep + 1]
    branches = np.concatenate([np.arange(a, b) for a, b in zip(starts, ends)])
    return model.replace(
        choice_offsets=np.arange(model.num_states + 1),
        branch_offsets=np.concatenate(([0], np.cumsum(ends - starts))),
        successors=model.successors[branches],
        lower=model.lower[branches],
        upper=model.upper[branches],
        choice_actions=model.choice_actions[keep],
    )
