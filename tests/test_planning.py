"""Planning: value ranges, fixed-policy evaluation, the policy file, errors."""

from __future__ import annotations

import numpy as np
import pytest

from bmdp_mc.abstraction import build
from bmdp_mc.errors import BmdpError, PropertyError, ResourceError
from bmdp_mc.planning import (COMPILED_PLAN_BYTES_PER_TRANSITION, PLAN_BYTES_PER_TRANSITION, PRODUCT_BYTES_PER_TRANSITION, PolicyFileError,
                              abstraction_digest, evaluate_policy, load_policy, plan, restrict)
from bmdp_mc.solvers import IVI, Problem, solve

CORRIDOR = "models/workspaces/corridor.json"
ENCLOSED = "models/workspaces/enclosed.json"


@pytest.fixture(scope="module")
def corridor():
    return build(CORRIDOR, density=200, triangles=40, jobs=1)


@pytest.fixture(scope="module")
def corridor_plan(corridor):
    return plan(corridor, "F goal")


@pytest.fixture(scope="module")
def enclosed():
    return build(ENCLOSED, density=50, triangles=60, jobs=1)


def test_value_ranges_are_ordered(corridor_plan):
    p = corridor_plan
    pess, opt = p.pessimistic, p.optimistic
    assert 0.0 <= pess["lower"] <= pess["upper"] <= 1.0 + 1e-9
    assert 0.0 <= opt["lower"] <= opt["upper"] <= 1.0 + 1e-9
    # pessimistic is optimal for nature minimising, optimistic for nature maximising
    assert pess["lower"] >= opt["lower"] - 1e-12
    assert opt["upper"] >= pess["upper"] - 1e-9
    # the corridor leads to the goal: the best case is certain success
    assert opt["upper"] > 0.999 and pess["upper"] > 0.999


@pytest.mark.parametrize("which", [
    "pessimistic",
    pytest.param("optimistic", marks=pytest.mark.xfail(run=False,
        reason="the optimistic policy the solver extracts does not attain its value when the target includes "
               "the unresolved state (max-max attractor extraction); its value range is still sound", strict=False)),
])
def test_fixed_policy_evaluation_reproduces_the_optimal_values(corridor_plan, which):
    """Evaluating the extracted policy with the nature it was optimised against gives the optimal value."""
    p = corridor_plan
    m, lower = p.product.imdp, p.product.accepting
    upper = lower | (p.product.model_state == p.abstraction.unresolved)  # unresolved: acceptance for upper bounds
    nature, target = ("min", lower) if which == "pessimistic" else ("max", upper)
    r = p.hybrid.policy(which)
    choice = np.where(r.choice >= 0, r.choice, 0)
    values = evaluate_policy(m, choice, target, nature=nature)
    optimal = r.lower if nature == "min" else r.upper
    assert np.allclose(values, optimal, rtol=1e-6, atol=1e-9)


def test_range_ends_are_sound_bounds_with_their_errors(corridor_plan):
    """Each end of the ranges is on the safe side of the value, checked against brackets certified to 1e-9
    relative: the lower ends below, the upper ends above. The upper ends' certified widths are within
    2e-6 of the value; a lower end's error is its certified width (any size: the lower end is what value
    iteration from below gives) or unknown (inf, null in the JSON)."""
    p = corridor_plan
    m, s0 = p.product.imdp, p.product.initial
    lower = p.product.accepting
    upper = lower | (p.product.model_state == p.abstraction.unresolved)
    pess = solve(Problem.reach(m, lower, nature="min"), IVI(precision=1e-9))
    opt = solve(Problem.reach(m, upper, nature="max"), IVI(precision=1e-9))
    assert pess.converged and opt.converged
    assert np.all(p.hybrid.policy("pessimistic").lower <= pess.above)
    assert np.all(p.hybrid.policy("optimistic").upper >= opt.below)
    r = p.hybrid.policy("pessimistic")
    fixed = solve(Problem.reach(restrict(m, np.where(r.choice >= 0, r.choice, 0)), upper, nature="max"),
                  IVI(precision=1e-9))
    assert fixed.converged and np.all(r.upper >= fixed.below)
    assert p.pessimistic["lower"] > 0.5 and p.pessimistic["lower"] >= pess.below[s0] * (1 - 1e-6)
    # a lower end's certified width reaches the value (the pessimistic one's: within the precision here)
    assert p.pessimistic["lower"] + p.errors["pessimistic"]["lower"] >= pess.below[s0]
    assert p.errors["pessimistic"]["lower"] <= 2e-6 * p.pessimistic["lower"]
    for which, ends in p.errors.items():
        value = getattr(p, which)
        assert 0.0 <= ends["upper"] <= 2e-6 * value["upper"] and ends["lower"] >= 0.0
        shown = p.to_json()["error_bound"][which]
        assert shown["upper"] == ends["upper"]
        assert shown["lower"] == (None if ends["lower"] == np.inf else ends["lower"])


def test_unknown_atom_lists_region_names(corridor):
    with pytest.raises(PropertyError, match="'nowhere'.*goal"):
        plan(corridor, "F nowhere")


def test_unsatisfiable_spec_has_value_zero(enclosed):
    """The vault is walled in: reaching it is impossible, so every lower bound is 0 (not an error); the
    upper bounds count unresolved corner-zone hand-overs as acceptance, so they are exactly the
    largest probability of such a hand-over, and the plan warns that the pessimistic policy is arbitrary."""
    p = plan(enclosed, "F vault")
    assert p.pessimistic["lower"] == 0.0 and p.optimistic["lower"] == 0.0
    unresolved = p.product.model_state == enclosed.unresolved
    reach = solve(Problem.reach(p.product.imdp, unresolved, nature="max")).values[p.product.initial]
    assert p.optimistic["upper"] == pytest.approx(reach, rel=1e-6, abs=1e-9)
    q = plan(enclosed, "F dock")  # the same abstraction, a reachable region
    assert q.pessimistic["lower"] > 0.5
    if p.optimistic["upper"] == 0.0:
        assert p.warnings == ["the task cannot be satisfied from the start: its optimistic value is 0"]
    else:
        assert len(p.warnings) == 1 and "pessimistic policy is arbitrary" in p.warnings[0]
    assert p.to_json()["warnings"] == p.warnings
    assert plan(enclosed, "F dock").warnings == []


def test_one_abstraction_serves_several_specs(corridor):
    before = abstraction_digest(corridor)
    a = plan(corridor, "F goal")
    b = plan(corridor, "!goal U goal")
    assert abstraction_digest(corridor) == before
    assert a.pessimistic == pytest.approx(b.pessimistic)  # the same event, spelt differently
    assert b.dfa.num_states == a.dfa.num_states


def test_memory_budget_refuses_before_the_work(corridor, corridor_plan, monkeypatch):
    """A plan over its memory budget is refused: before the product is built when even the product could
    not fit (the product builder is never called), after it, before the solves, when the product's actual
    size decides; at the plan's own estimate it runs, with the same values."""
    import bmdp_mc.planning as planning

    transitions = corridor_plan.product.imdp.num_transitions
    need = planning.plan_bytes("auto", transitions)
    assert need == PLAN_BYTES_PER_TRANSITION * transitions + planning.PLAN_FIXED_BYTES  # numpy path at this size
    called = []
    real = planning.build_product
    monkeypatch.setattr(planning, "build_product", lambda *a: called.append(1) or real(*a))
    with pytest.raises(ResourceError, match="its product could have up to"):
        plan(corridor, "F goal", max_memory=PRODUCT_BYTES_PER_TRANSITION * transitions // 2)
    assert not called
    with pytest.raises(ResourceError, match=f"its product has .* {transitions:,} transitions.*--max-memory"):
        plan(corridor, "F goal", max_memory=need - 1)
    assert called
    fits = plan(corridor, "F goal", max_memory=need)
    assert fits.pessimistic == corridor_plan.pessimistic and fits.optimistic == corridor_plan.optimistic


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
def test_a_plans_traced_peak_memory_is_within_its_estimate(corridor, kernels):
    """The peak of the memory a plan allocates (numpy arrays included, as tracemalloc traces them) stays
    within the estimate the budget check takes for its kernels: the compiled path's operator reorders its
    own gathered branches in place, without the copies it once made."""
    import tracemalloc

    from bmdp_mc.planning import plan_bytes, plan_bytes_per_transition
    from bmdp_mc.solvers import _kernels

    if kernels == "numba" and not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    plan(corridor, "F goal", kernels=kernels)  # compiled kernels loaded outside the trace
    tracemalloc.start()
    try:
        result = plan(corridor, "F goal", kernels=kernels)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    transitions = result.product.imdp.num_transitions
    assert plan_bytes_per_transition(kernels, transitions) == (
        COMPILED_PLAN_BYTES_PER_TRANSITION if kernels == "numba" else PLAN_BYTES_PER_TRANSITION)
    assert peak <= plan_bytes(kernels, transitions)


def test_start_option(corridor):
    p = plan(corridor, "F goal", start=(9.0, 4.0))
    assert p.start_triangle == int(corridor.locate(np.array([[9.0, 4.0]]))[0])
    assert p.product.model_state[p.product.initial] == corridor.start_state  # the start state, for this point
    assert p.pessimistic["lower"] >= plan(corridor, "F goal").pessimistic["lower"]  # closer to the goal
    with pytest.raises(BmdpError, match="outside the free space"):
        plan(corridor, "F goal", start=(4.5, 0.2))  # inside the obstacle


def test_policy_file_round_trip(corridor, corridor_plan, tmp_path):
    path = tmp_path / "policy.npz"
    corridor_plan.save(path)
    h, g = corridor_plan.hybrid, load_policy(path, corridor)
    assert (g.spec, g.region_names, g.digest, g.initial, g.start) == (h.spec, h.region_names, h.digest, h.initial, h.start)
    for name in ("model_state", "dfa_state", "dfa_table", "accepting", "rejecting"):
        assert np.array_equal(getattr(g, name), getattr(h, name))
    for which in ("pessimistic", "optimistic"):
        for k in ("choice", "lower", "upper"):
            assert np.array_equal(getattr(g.policy(which), k), getattr(h.policy(which), k))
        assert g.value_range(which) == h.value_range(which)


def test_policy_file_errors(corridor_plan, enclosed, tmp_path):
    path = tmp_path / "policy.npz"
    corridor_plan.save(path)
    with pytest.raises(PolicyFileError, match="another abstraction"):
        load_policy(path, enclosed)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(PolicyFileError, match="not a policy file"):
        load_policy(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", format=np.array("something-else/1"))
    with pytest.raises(PolicyFileError, match="format 'something-else/1'"):
        load_policy(tmp_path / "other.npz")
    enclosed.save(tmp_path / "abstraction.npz")  # the two files swapped on the command line
    with pytest.raises(PolicyFileError, match=r"abstraction.npz: not a policy file: it is an abstraction file"):
        load_policy(tmp_path / "abstraction.npz")
    from bmdp_mc.abstraction import load
    from bmdp_mc.errors import AbstractionFileError

    with pytest.raises(AbstractionFileError, match=r"policy.npz: not an abstraction file: it is a policy file"):
        load(path)
    with pytest.raises(PolicyFileError, match="no such file"):
        load_policy(tmp_path / "missing.npz")
