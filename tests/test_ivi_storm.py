"""The native solver against Storm's robust value iteration, through stormpy directly.

The Storm model is built in memory with ``SparseMatrixBuilder[Interval]`` (independently of
:mod:`bmdp_mc.solvers.storm`). Graph-preserving models are compared on unbounded ``F`` and ``U``; models
with zero lower bounds on step-bounded ``F<=k`` / ``U<=k`` (Storm refuses their unbounded queries).
"""

from __future__ import annotations

import numpy as np
import pytest

from bmdp_mc.solvers import IVI, Controller, Problem, solve
from bmdp_mc.solvers import _kernels
from bmdp_mc.solvers._random import random_imdp

stormpy = pytest.importorskip("stormpy")
stormpy.developer.set_log_level(stormpy.developer.LogLevel.ERR)

PRECISION = 1e-12
COMBOS = [(True, "min"), (True, "max"), (False, "min"), (False, "max")]


def storm_model(model, labels):
    n, m, t = model.num_states, model.num_choices, model.num_transitions
    builder = stormpy.datastructures.SparseMatrixBuilder[stormpy.Interval](
        rows=m, columns=n, entries=t, force_dimensions=True, has_custom_row_grouping=True, row_groups=n
    )
    rows = np.repeat(np.arange(m), np.diff(model.branch_offsets))
    values = [stormpy.Interval(a, b) for a, b in zip(model.lower.tolist(), model.upper.tolist())]
    builder.add_next_values(rows.tolist(), model.successors.tolist(), values, model.choice_offsets[:-1].tolist())
    labeling = stormpy.models.StateLabeling(n)
    for name, mask in labels.items():
        labeling.add_label(name)
        for s in np.flatnonzero(mask):
            labeling.add_label_to_state(name, int(s))
    labeling.add_label("init")
    labeling.add_label_to_state("init", int(model.initial))
    components = stormpy.models.SparseModelComponents[stormpy.Interval](
        transition_matrix=builder.build(), state_labeling=labeling
    )
    return stormpy.models.SparseMdp[stormpy.Interval](components)


def storm_values(smodel, formula: str, maximize: bool, nature: str) -> np.ndarray:
    env = stormpy.Environment()
    mm = env.solver().min_max()
    mm.method = type(mm.method).VALUE_ITERATION
    mm.precision = stormpy.Rational(PRECISION)
    mm.relative_termination_criterion = False
    robust = (nature == "min") == maximize  # ROBUST: nature works against the controller
    mode = stormpy.UncertaintyResolutionMode.ROBUST if robust else stormpy.UncertaintyResolutionMode.COOPERATIVE
    prop = stormpy.parse_properties(("Pmax" if maximize else "Pmin") + "=? " + formula)[0]
    result = stormpy.model_checking(smodel, prop, uncertainty_resolution_mode=mode, environment=env)
    return np.asarray(result.get_value_vector())


def models(count, seed, **kw):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(20, 200))
        yield random_imdp(n, choices=int(rng.integers(1, 5)), successors=int(rng.integers(1, 5)),
                          goal_fraction=0.05, trap_fraction=0.05, exits=float(rng.choice([0.0, 0.3])),
                          seed=rng, **kw)


@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_unbounded_graph_preserving(maximize, nature):
    rng = np.random.default_rng(1)
    for m in models(12, seed=100 + maximize + 2 * (nature == "max"), point_fraction=0.2):
        assert m.is_graph_preserving
        c = rng.random(m.num_states) < 0.8
        sm = storm_model(m, {"goal": m.labels["goal"], "c": c})
        goal = m.labels["goal"]
        for formula, constraint in (('[F "goal"]', None), ('["c" U "goal"]', c)):
            ref = storm_values(sm, formula, maximize, nature)
            problem = Problem.reach(m, goal, controller=Controller.of(maximize), constraint=constraint, nature=nature)
            sol = solve(problem, IVI(precision=PRECISION, relative=False))
            assert np.abs(sol.values - ref).max() <= 1e-6, formula


@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_bounded_with_zero_lower_bounds(maximize, nature):
    rng = np.random.default_rng(2)
    for m in models(10, seed=200 + maximize + 2 * (nature == "max"), zero_fraction=0.3, point_fraction=0.1):
        c = rng.random(m.num_states) < 0.8
        sm = storm_model(m, {"goal": m.labels["goal"], "c": c})
        goal = m.labels["goal"]
        for k in (1, 4, 25):
            for formula, constraint in ((f'[F<={k} "goal"]', None), (f'["c" U<={k} "goal"]', c)):
                ref = storm_values(sm, formula, maximize, nature)
                problem = Problem.reach(m, goal, controller=Controller.of(maximize), constraint=constraint, steps=k,
                                        nature=nature)
                sol = solve(problem)
                assert np.abs(sol.values - ref).max() <= 1e-9, formula


def test_storm_refuses_unbounded_with_zero_lower_bounds():
    """Why the bounded comparison: Storm will not do unbounded reachability with a [0, u] interval."""
    m = random_imdp(30, zero_fraction=0.3, seed=5)
    assert not m.is_graph_preserving
    sm = storm_model(m, {"goal": m.labels["goal"]})
    with pytest.raises(Exception, match="graph.preserv"):
        storm_values(sm, '[F "goal"]', True, "min")


@pytest.mark.parametrize("compiled", [False, True])
def test_larger_model_with_many_iterations(compiled, monkeypatch):
    if compiled and not _kernels.enabled():
        pytest.skip("numba not installed (or disabled)")
    monkeypatch.setattr(_kernels, "for_size", (lambda t: _kernels.compiled()) if compiled else (lambda t: None))
    m = random_imdp(3000, choices=4, successors=2, exits=0.2, seed=9)
    sm = storm_model(m, {"goal": m.labels["goal"]})
    for maximize, nature in COMBOS:
        ref = storm_values(sm, '[F "goal"]', maximize, nature)
        sol = solve(Problem.reach(m, m.labels["goal"], controller=Controller.of(maximize), nature=nature),
                    IVI(precision=PRECISION, relative=False))
        assert sol.iterations > 20
        assert np.abs(sol.values - ref).max() <= 1e-6
