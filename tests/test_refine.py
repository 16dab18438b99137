"""Refinement (bmdp_mc.abstraction.refine, bmdp-mc refine): monotone rounds that close the range, a
result bitwise equal to recomputing every triangle, files that round-trip and feed every command, and
the chain's own value and the simulated robot inside every round's range."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bmdp_mc.abstraction import build, load
from bmdp_mc.abstraction.build import entry_states
from bmdp_mc.abstraction.intervals import Rows, assemble_imdp
from bmdp_mc.abstraction.refinement import refine, refine_rounds, split, split_scores
from bmdp_mc.abstraction.validate import validate
from bmdp_mc.cli import main
from bmdp_mc.planning import plan
from bmdp_mc.simulation import simulate
from bmdp_mc.solvers import Problem, solve
from chain_oracle import chain_point_mdp

SPEC = "F goal"


@pytest.fixture(scope="module")
def coarse(small_file):
    """The small map at a coarse density: a wide range at the start ([0.46, 1])."""
    return build(small_file, density=100, jobs=1)


@pytest.fixture(scope="module")
def rounds(coarse):
    return list(refine_rounds(coarse, SPEC, per_round=8, budget=None, until_gap=0.02, jobs=1))


def test_rounds_are_monotone_and_close_the_range(coarse, rounds):
    rows = [r for _, _, r in rounds]
    assert rows[0].round == 0 and rows[0].states == coarse.imdp.num_states and rows[0].splits == 0
    assert rows[0].gap > 0.4
    for before, after in zip(rows, rows[1:]):
        assert after.lower >= before.lower and after.upper <= before.upper
        assert after.states == before.states + 2 * after.splits  # each split adds a state on both sides
        assert after.start_radius <= before.start_radius
        assert after.total_cpu_seconds >= before.total_cpu_seconds
        assert after.total_seconds > before.total_seconds
    assert rows[-1].gap <= 0.02 < rows[-2].gap  # stopped at the gap, not before
    assert [r.round for r in rows] == list(range(len(rows)))


def test_every_range_holds_the_chain_value_and_closes_toward_it(coarse, rounds):
    """The chain itself as a point MDP (every sampled entry node a state): its value (unresolved as
    failure) lies in every round's range, and the refined abstraction gives the same chain value, which
    the last lower bound approaches ten times more closely than the first."""
    values = []
    for a in (coarse, rounds[-1][0]):
        model = chain_point_mdp(a)
        values.append(solve(Problem.reach(model, model.labels["goal"], nature="min")).values[model.initial])
    value = values[0]
    assert values[1] == pytest.approx(value, rel=1e-9)
    for _, _, row in rounds:
        assert row.lower <= value + 1e-9 and value <= row.upper + 1e-9
    assert value - rounds[-1][2].lower < 0.1 * (value - rounds[0][2].lower)


def test_rows_are_the_plans_of_the_rounds(rounds):
    for A, P, row in rounds[:3]:
        fresh = plan(A, SPEC)
        assert (row.lower, row.upper) == (fresh.pessimistic["lower"], fresh.optimistic["upper"])
        assert (row.states, row.transitions) == (A.imdp.num_states, A.imdp.num_transitions)


def test_simulated_success_inside_every_round(rounds):
    """Monte Carlo of the SDE under each round's pessimistic policy, from the start point the range is
    for: its Wilson interval meets [lower, upper]."""
    for A, P, row in rounds[:: max(1, len(rounds) // 4)]:
        lo, hi = simulate(A, P, runs=1500, seed=row.round).summary()["ci95"]
        assert hi >= row.lower and lo <= row.upper, (row, lo, hi)


def test_split_equals_recomputing_every_triangle(rounds):
    """The incremental rounds give bitwise the model of recomputing all triangles with the final segments."""
    from bmdp_mc.abstraction import refinement as module

    A = rounds[-1][0]
    assert int(A.options["refined"]) == sum(r.splits for _, _, r in rounds)
    live = [q for q in range(A.num_triangles) if A.actions(q)]
    intervals, start = [Rows.pack([]) for _ in range(A.num_triangles)], None
    for q, rows, first in module._recompute(*module._recompute_args(A, A.states, live, A.start_radius)):
        intervals[q] = rows
        start = first if first is not None else start
    nb = A.triangulation.neighbors
    targets = [[k for k in range(3) if nb[q, k] >= 0] for q in range(A.num_triangles)]
    fresh = assemble_imdp(A.triangulation, targets, A.states, intervals, start, A.start_triangle)
    for name in ("choice_offsets", "branch_offsets", "successors", "lower", "upper", "choice_actions"):
        assert np.array_equal(getattr(fresh, name), getattr(A.imdp, name)), name
    assert fresh.action_names == A.imdp.action_names


def test_pieces_nest_in_the_split_segment(coarse):
    """A split state's pieces span it exactly, on both sides of its edge, and every robot entering is
    in one of them."""
    P = plan(coarse, SPEC)
    scores = split_scores(P)
    s = int(np.argmax(scores))
    B = split(coarse, np.array([s]), jobs=1)
    assert len(B.states) == len(coarse.states) + 2
    q, e = int(coarse.states.triangle[s]), int(coarse.states.edge[s])
    lo, hi = coarse.states.span[s]
    new = B.states.span[B.states.first[q, e]: B.states.first[q, e] + B.states.counts[q, e]]
    inside = new[(new[:, 0] >= lo) & (new[:, 1] <= hi)]
    assert len(inside) == 2 and inside[0, 0] == lo and inside[1, 1] == hi and inside[0, 1] == inside[1, 0]
    r = int(coarse.triangulation.neighbors[q, e])
    j = int(np.flatnonzero(coarse.triangulation.neighbors[r] == q)[0])
    assert B.states.counts[r, j] == coarse.states.counts[r, j] + 1
    default = entry_states(coarse.triangulation, float(coarse.options["h"]))
    assert np.array_equal(default.span, coarse.states.span)  # the built segments are the default ones


def test_refined_file_round_trips_bit_for_bit(rounds, tmp_path):
    A = rounds[-1][0]
    first, second = tmp_path / "a.npz", tmp_path / "b.npz"
    A.save(first)
    B = load(first)
    B.save(second)
    assert first.read_bytes() == second.read_bytes()
    for name in ("successors", "lower", "upper", "choice_offsets"):
        assert np.array_equal(getattr(A.imdp, name), getattr(B.imdp, name))
    assert np.array_equal(A.states.span, B.states.span) and B.options == A.options
    assert plan(B, SPEC).pessimistic["lower"] == rounds[-1][2].lower


def test_budget_zero_returns_the_input(coarse):
    assert refine(coarse, SPEC, budget=0) is coarse
    assert [r.round for _, _, r in refine_rounds(coarse, SPEC, budget=0)] == [0]


def test_bad_arguments(coarse):
    for kwargs in ({"budget": -1.0}, {"until_gap": float("nan")}, {"per_round": 0}):
        with pytest.raises(ValueError):
            next(refine_rounds(coarse, SPEC, **kwargs))


def test_refined_file_feeds_every_command(rounds, tmp_path, capsys):
    A = rounds[-1][0]
    path = tmp_path / "refined.npz"
    A.save(path)
    policy = tmp_path / "policy.npz"
    assert main(["plan", str(path), "--spec", SPEC, "-o", str(policy), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pessimistic"]["lower"] == rounds[-1][2].lower
    assert main(["simulate", str(path), str(policy), "--runs", "20", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runs"] == 20
    assert main(["export", str(path), "-f", "drn", "-o", str(tmp_path / "m.drn")]) == 0
    report = validate(A, pairs=3, paths=200, seed=1)
    assert report.share_inside >= 0.9


def test_cli_rows_and_json(coarse, tmp_path, capsys):
    source, out = tmp_path / "coarse.npz", tmp_path / "fine.npz"
    coarse.save(source)
    argv = ["refine", str(source), "--spec", SPEC, "-o", str(out), "--budget", "1", "--per-round", "8",
            "--simulate", "50", "--jobs", "1", "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["rounds"]
    assert len(rows) >= 2 and doc["output"] == str(out)
    for row in rows:
        assert {"round", "states", "transitions", "seconds", "total_seconds", "lower", "upper", "gap", "success",
                "ci95"} <= set(row)
        assert row["gap"] == pytest.approx(row["upper"] - row["lower"], abs=1e-15)
    assert load(out).imdp.num_states == rows[-1]["states"]
    assert main(argv[:-1]) == 0  # the text rows
    text = capsys.readouterr().out.splitlines()
    assert text[0].split()[:3] == ["round", "states", "trans."] and len(text) >= 3


def test_cli_errors_are_one_line(coarse, tmp_path, capsys):
    source, out = tmp_path / "coarse.npz", tmp_path / "x.npz"
    coarse.save(source)
    before = source.read_bytes()
    for argv, needle in (
        (["refine", str(source), "--spec", SPEC, "-o", str(source)], "input"),
        (["refine", str(source), "--spec", "F nowhere", "-o", str(out)], "nowhere"),
        (["refine", str(tmp_path / "missing.npz"), "--spec", SPEC, "-o", str(out)], "missing.npz"),
    ):
        assert main(argv) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and len(captured.err.strip().splitlines()) == 1 and needle in captured.err
    with pytest.raises(SystemExit) as exc:
        main(["refine", str(source), "--spec", SPEC, "-o", str(out), "--budget", "-1"])
    assert exc.value.code == 2 and "--budget" in capsys.readouterr().err
    assert source.read_bytes() == before and not out.exists()


def test_shrinking_the_start_state_narrows_its_intervals(coarse):
    """The start state's radius halves down to 1.5 fine spacings; its intervals nest in the old ones and
    nothing else changes."""
    B = split(coarse, np.array([coarse.start_state]), jobs=1)
    assert B.start_radius == 0.75 and len(B.states) == len(coarse.states)
    s = coarse.start_state
    for action in coarse.actions(coarse.start_triangle):
        old, new = coarse.state_intervals(s, action), B.state_intervals(s, action)
        assert set(new) <= set(old)
        assert all(old[k][0] <= lo and hi <= old[k][1] for k, (lo, hi) in new.items())
    m0, m1 = coarse.imdp, B.imdp
    c = int(m0.choice_offsets[s])
    b = int(m0.branch_offsets[c])
    assert np.array_equal(m0.lower[:b], m1.lower[:b]) and np.array_equal(m0.upper[:b], m1.upper[:b])
    while B.start_radius > 0.5:
        B = split(B, np.array([B.start_state]), jobs=1)
    assert B.start_radius == 0.5
    with pytest.raises(ValueError, match="smallest"):
        split(B, np.array([B.start_state]), jobs=1)
