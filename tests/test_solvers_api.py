"""The one way to solve (bmdp_mc.solvers): problems validated once, frozen solver configurations, one
Solution type from both solvers, and the cross-check with its bounded fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bmdp_mc import IMDP
from bmdp_mc.imdp import Rewards
from bmdp_mc.solvers import (IVI, Controller, Kind, Nature, Problem, Solution, Storm, compare, solve,
                             solve_natures)


def example() -> IMDP:
    """``s0 -go-> {[0, 0.6]: goal, [0.4, 1]: trap}``: not graph-preserving (a zero lower bound)."""
    chain = {0: {"go": {1: (0.0, 0.6), 2: (0.4, 1.0)}}, 1: {"s": {1: 1.0}}, 2: {"s": {2: 1.0}}}
    return IMDP.from_dict(chain, labels={"goal": [1], "trap": [2]})


def test_problem_takes_enums_or_their_values():
    m = example()
    given = Problem.reach(m, m.labels["goal"], controller="min", nature="max")
    assert given.controller is Controller.MIN and given.nature is Nature.OPTIMISTIC and given.kind is Kind.REACH
    assert not given.maximize and not given.is_reward
    again = given.replace(nature=Nature.PESSIMISTIC)
    assert again.nature is Nature.PESSIMISTIC and again.controller is Controller.MIN


@pytest.mark.parametrize("build, message", [
    (lambda m: Problem.reach(m, np.array([0, 1, 0])), "target must be a bool mask"),
    (lambda m: Problem.reach(m, m.labels["goal"], constraint=np.ones(2, dtype=bool)), "constraint must be a bool"),
    (lambda m: Problem.reach(m, m.labels["goal"], steps=1.5), "steps must be a non-negative integer"),
    (lambda m: Problem.reach(m, m.labels["goal"], nature="robust"), "nature must be 'min' or 'max'"),
    (lambda m: Problem.reach(m, m.labels["goal"], controller="up"), "controller must be 'max' or 'min'"),
    (lambda m: Problem(m, Kind.REWARD, m.labels["goal"]), "rewards are given exactly for reward problems"),
    (lambda m: Problem(m, Kind.CUMULATIVE, None, rewards=Rewards(state=np.ones(3))), "needs a step bound"),
    (lambda m: Problem(m, Kind.NEXT, None), "needs a target"),
])
def test_problem_is_validated_when_built(build, message):
    with pytest.raises(ValueError, match=message):
        build(example())


@pytest.mark.parametrize("make, message", [
    (lambda: IVI(precision=0.0), "precision must be a finite number > 0"),
    (lambda: IVI(precision=float("nan")), "precision must be a finite number > 0"),
    (lambda: IVI(certify="above"), "certify must be one of"),
    (lambda: IVI(kernels="gpu"), "kernels must be one of"),
    (lambda: IVI(max_iterations=-1), "max_iterations must be a non-negative integer"),
    (lambda: Storm(precision=-1e-9), "precision must be a finite number > 0"),
])
def test_solver_configurations_are_validated(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_solver_configurations_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        IVI().precision = 1e-3
    with pytest.raises(dataclasses.FrozenInstanceError):
        Storm().policy = False


def test_solve_natures_is_both_solves():
    m = example()
    problem = Problem.reach(m, m.labels["goal"])
    low, high = solve_natures(problem)
    alone = solve(problem.replace(nature="max"))
    assert isinstance(low, Solution) and np.array_equal(high.values, alone.values)
    assert low.values[0] == 0.0 and high.values[0] == pytest.approx(0.6, abs=1e-9)
    assert np.all(low.below <= low.values) and np.all(low.values <= low.above)


def test_reward_and_cumulative_problems_solve_to_expected_rewards():
    m = IMDP.from_dict({0: {"go": {1: (0.5, 0.5), 0: (0.5, 0.5)}}, 1: {"stay": {1: 1.0}}}, labels={"goal": [1]})
    rewards = Rewards(state=np.array([1.0, 0.0]))
    reward = solve(Problem.reward(m, rewards, m.labels["goal"]))
    assert reward.values[0] == pytest.approx(2.0, abs=1e-8) and reward.values[1] == 0.0
    cumulative = solve(Problem.cumulative(m, rewards, 2))
    assert cumulative.values[0] == pytest.approx(1.5) and cumulative.iterations == 2


def test_storm_gives_the_same_solution_type():
    pytest.importorskip("stormpy")
    m = IMDP.from_dict({0: {"go": {1: (0.2, 0.5), 2: (0.5, 0.8)}}, 1: {"s": {1: 1.0}}, 2: {"s": {2: 1.0}}},
                       labels={"goal": [1]})
    problem = Problem.reach(m, m.labels["goal"])
    native, storm = solve(problem), solve(problem, Storm())
    assert isinstance(storm, Solution) and storm.iterations == 0 and storm.error_bound == np.inf
    assert storm.values[0] == pytest.approx(native.values[0], abs=1e-9) == pytest.approx(0.2)


def test_compare_falls_back_to_a_step_bound_without_graph_preservation():
    pytest.importorskip("stormpy")
    m = example()  # a [0, 0.6] interval: not graph-preserving
    compared = compare(Problem.reach(m, m.labels["goal"]), fallback_steps=7)
    assert compared.comparison == "bounded k=7" and compared.steps == 7 and compared.max_abs_diff <= 1e-9
    bounded = solve_natures(Problem.reach(m, m.labels["goal"], steps=7))
    assert np.array_equal(compared.native_lower, bounded[0].values)
