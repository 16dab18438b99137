"""The plan figures: the view of a plan (per-triangle values, the route of the pessimistic policy) and
what the route, value and trajectory figures show (axis labels, legend, title, colour scale)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from bmdp_mc.abstraction import build  # noqa: E402
from bmdp_mc.planning import plan  # noqa: E402
from bmdp_mc.plotting import plot_workspace  # noqa: E402
from bmdp_mc.plotting_policy import plan_view, plot_route, plot_trajectories, plot_values, route_legs  # noqa: E402
from bmdp_mc.simulation import simulate  # noqa: E402

#: A 6 x 3 room with a wall in the middle and two regions: the task "a, then b" has two legs.
TWO_ROOMS = {
    "name": "two_rooms",
    "bounds": [0, 0, 6, 3],
    "obstacles": [[2.8, 0, 3.2, 1.8]],
    "regions": {"a": [1.0, 2.2, 1.6, 2.8], "b": [4.4, 0.2, 5.0, 0.8]},
    "start": [0.5, 0.5],
    "robot": {"sigma": 0.1, "umax": 1.0},
    "triangles": 120,
}
SPEC = "F(a & X F b)"


@pytest.fixture(scope="module")
def two_rooms(tmp_path_factory):
    path = tmp_path_factory.mktemp("ws") / "two_rooms.json"
    path.write_text(json.dumps(TWO_ROOMS))
    abstraction = build(path, density=200, jobs=1)
    return abstraction, plan(abstraction, SPEC)


def test_view_values_at_the_start_are_the_plans_ranges(two_rooms):
    abstraction, result = two_rooms
    view = plan_view(result, "seq")
    q0 = result.start_triangle
    assert view.pessimistic.shape == view.optimistic.shape == (abstraction.num_triangles,)
    assert view.pessimistic[q0] == result.pessimistic["lower"]
    assert view.optimistic[q0] == result.optimistic["upper"]
    finite = np.isfinite(view.pessimistic) & np.isfinite(view.optimistic)
    assert finite.all()  # every triangle is reachable in the first stage on this map
    assert np.all((0 <= view.pessimistic) & (view.pessimistic <= view.optimistic + 1e-12) & (view.optimistic <= 1))


def test_route_follows_neighbours_and_the_dfa_to_acceptance(two_rooms):
    abstraction, result = two_rooms
    view = plan_view(result, "seq")
    tri, hybrid = abstraction.triangulation, result.hybrid
    assert view.route_end == "accepted"
    assert view.route[0].triangle == result.start_triangle
    assert view.route[0].dfa_state == hybrid.dfa_state[hybrid.initial]
    for step, following in zip(view.route, view.route[1:]):
        assert step.next_triangle in tri.neighbors[step.triangle]
        assert following.triangle == step.next_triangle
        assert following.dfa_state == hybrid.dfa_table[step.dfa_state, tri.region[step.next_triangle] + 1]
    last = view.route[-1]
    assert hybrid.accepting[hybrid.dfa_table[last.dfa_state, tri.region[last.next_triangle] + 1]]
    assert tri.region_names[tri.region[last.next_triangle]] == "b"
    # the legs are the DFA stages: start -> a, then a -> b
    legs = route_legs(view)
    assert [label for label, _ in legs] == ["start \u2192 a", "a \u2192 b"]
    assert sum(len(steps) for _, steps in legs) == len(view.route)
    assert len({steps[0].dfa_state for _, steps in legs}) == 2


def test_route_of_an_impossible_task_says_why_it_stops(two_rooms):
    abstraction, _ = two_rooms
    view = plan_view(plan(abstraction, "!a U (a & b)"), "never")  # a and b are disjoint: rejected at once
    assert view.route_end in ("rejected", "loop", "no action")
    assert np.nanmax(view.optimistic) == 0.0


def _svg_text(path) -> str:
    text = path.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text
    return text


def test_route_figure_has_labels_legend_and_title(two_rooms, tmp_path):
    abstraction, result = two_rooms
    view = plan_view(result, "seq")
    svg = _svg_text(plot_route(abstraction.workspace, view, tmp_path / "route.svg"))
    for text in ("x (m)", "y (m)", "seq: route of the pessimistic policy", SPEC.replace("&", "&amp;"),
                 "leg 1: start \u2192 a", "leg 2: a \u2192 b", "obstacle", "labelled region", "start (0.5, 0.5)"):
        assert text in svg, text
    png = plot_route(abstraction.workspace, view, tmp_path / "route.png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_value_figure_is_linear_from_0_to_1_with_a_colour_bar(two_rooms, tmp_path):
    abstraction, result = two_rooms
    svg = _svg_text(plot_values(abstraction.workspace, plan_view(result, "seq"), tmp_path / "values.svg"))
    assert "probability of satisfying seq" in svg  # the colour bar's label
    assert "seq: probability of satisfying the task when starting in each triangle" in svg
    assert "guaranteed: pessimistic policy, lower bound" in svg and "at best: optimistic policy, upper bound" in svg
    ticks = {float(t) for t in re.findall(r">\s*([01]\.[0-9])\s*<", svg)}
    assert {0.0, 0.2, 0.4, 0.6, 0.8, 1.0} <= ticks  # linear ticks, no log10 exponents
    assert "log" not in svg.lower().replace("dialog", "")


def test_trajectory_figure_counts_successes_and_failures(two_rooms, tmp_path):
    abstraction, result = two_rooms
    outcome = simulate(abstraction, result, runs=6, seed=3, record=6, max_time=3.0)  # short: some time out
    ok = outcome.status == 1
    svg = _svg_text(plot_trajectories(abstraction.workspace, abstraction.triangulation, outcome.paths, ok,
                                      tmp_path / "runs.svg", title="seq: 6 runs", formula=SPEC))
    assert "x (m)" in svg and "seq: 6 runs" in svg
    assert f"successful run ({int(ok.sum())})" in svg
    if (~ok).any():
        assert f"({int((~ok).sum())})" in svg and "failed run" in svg


def test_workspace_figure_has_axis_labels_and_legend(two_rooms, tmp_path):
    abstraction, _ = two_rooms
    fig = plot_workspace(abstraction.workspace, abstraction.triangulation, tmp_path / "map.png")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"obstacle", "labelled region", "triangle edge"} <= set(labels)


def test_svg_files_are_reproducible(two_rooms, tmp_path):
    abstraction, result = two_rooms
    view = plan_view(result, "seq")
    a = plot_route(abstraction.workspace, view, tmp_path / "a.svg").read_bytes()
    b = plot_route(abstraction.workspace, view, tmp_path / "b.svg").read_bytes()
    assert a == b


def test_route_figure_draws_the_views_segments(two_rooms, tmp_path):
    import dataclasses

    abstraction, result = two_rooms
    view = plan_view(result, "seq")
    tri = abstraction.triangulation
    edges = np.stack([tri.vertices[tri.triangles[:3, 0]], tri.vertices[tri.triangles[:3, 1]]], axis=1)  # (3, 2, 2)
    svg = _svg_text(plot_route(abstraction.workspace, dataclasses.replace(view, segments=edges), tmp_path / "s.svg"))
    assert "segment" in svg
    assert "segment" not in _svg_text(plot_route(abstraction.workspace, view, tmp_path / "n.svg"))
