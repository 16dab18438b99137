"""The whole abstraction: interval MDP validity, API, file round trip, determinism, Monte Carlo agreement, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bmdp_mc.abstraction import Abstraction, ActionError, build, load
from bmdp_mc.abstraction.boundary import triangle_intervals
from bmdp_mc.abstraction.build import AbstractionError
from bmdp_mc.abstraction.intervals import FAILURE_LABEL
from bmdp_mc.abstraction.validate import check_pair, validate
from bmdp_mc.cli import main
from bmdp_mc.errors import AbstractionFileError
from bmdp_mc.imdp import SUM_TOLERANCE
from bmdp_mc.workspace import load_workspace
from conftest import SMALL

ROOT = Path(__file__).resolve().parents[1]
WAREHOUSE = ROOT / "models" / "warehouse.json"


@pytest.fixture(scope="module")
def warehouse() -> Abstraction:
    return build(WAREHOUSE, density=100, jobs=2)


def test_warehouse_intervals_are_valid(warehouse):
    a, m = warehouse, warehouse.imdp
    n = a.num_triangles
    assert 826 * 0.95 <= n <= 826 * 1.05
    assert m.num_states == n + 1 and a.failure == n
    assert np.all((0 <= m.lower) & (m.lower <= m.upper) & (m.upper <= 1))
    sum_lo = np.add.reduceat(m.lower, m.branch_offsets[:-1])
    sum_hi = np.add.reduceat(m.upper, m.branch_offsets[:-1])
    assert np.all(sum_lo <= 1 + SUM_TOLERANCE) and np.all(sum_hi >= 1 - SUM_TOLERANCE)
    # every node's distribution sums to one, so the bounds bracket 1 with room for rounding only
    assert np.all(np.abs(a.exits.sum(axis=1) - 1) < 1e-9)
    # one action per free neighbour, aiming at it, named go<q'>
    nb = a.triangulation.neighbors
    for q in range(n):
        assert a.actions(q) == [int(t) for t in nb[q] if t >= 0]
        assert m.choice_names(q) == [f"go{t}" for t in a.actions(q)]
        for t in a.actions(q):
            iv = a.intervals(q, t)
            assert set(iv) <= set(np.where(nb[q] >= 0, nb[q], a.failure).tolist())
            assert iv[t][1] > 0.5  # the target is reachable with a high probability from some node
    assert m.choice_names(a.failure) == ["absorb"]
    assert set(m.labels) == set(load_workspace(WAREHOUSE).region_names) | {FAILURE_LABEL}
    assert m.labels[FAILURE_LABEL].tolist() == [False] * n + [True]
    for i, name in enumerate(a.triangulation.region_names):
        assert np.array_equal(m.labels[name][:n], a.triangulation.region == i)
    assert m.initial == int(a.locate(np.array([[1.0, 1.0]]))[0])


def test_intervals_are_exactly_the_extremes_over_the_states(warehouse):
    """No epsilon padding: lo and hi are the min and max of the merged exit probabilities over the
    coarse nodes beyond the strip and the strip's nodes beyond the margin, recomputed here from the
    saved chain data, bit for bit (so exact zeros stay zeros); unreachable successors are absent."""
    a = warehouse
    o = a.options
    for q in range(0, a.num_triangles, 7):
        nb = a.triangulation.neighbors[q]
        choices = [(a.node_policy(q, t).astype(np.int64), a.node_exits(q, t)) for t in a.actions(q)]
        recomputed = triangle_intervals(
            a.triangles[q], a.chain_nodes(q), choices, np.where(nb >= 0, nb, a.failure), h=o["h"],
            directions=o["directions"], sigma=0.1, umax=1.0, margin=o["margin"], origin=o["origin"],
            factor=o["strip_factor"], width=o["strip_width"],
        )
        for t, (succ, lo, hi) in zip(a.actions(q), recomputed):
            assert a.intervals(q, t) == {int(s): (float(l), float(u)) for s, l, u in zip(succ, lo, hi)}
            assert np.all(hi > 0)


def test_api_errors_name_the_culprit(small):
    with pytest.raises(ActionError, match="triangle 0 has no action aiming at 99999"):
        small.intervals(0, 99999)
    with pytest.raises(ActionError, match="outside"):
        small.actions(small.num_triangles)
    with pytest.raises(AbstractionError, match="density"):
        build(load_workspace(WAREHOUSE), density=-1)
    with pytest.raises(AbstractionError, match="holds no chain node"):
        build(load_workspace(WAREHOUSE), density=0.5)
    from bmdp_mc.workspace import Workspace

    clash = Workspace.from_dict({**SMALL, "regions": {"failure": [3.2, 2.2, 3.8, 2.8]}})
    with pytest.raises(AbstractionError, match="'failure' is reserved"):
        build(clash, density=100)
    with pytest.raises(AbstractionError, match="directions"):
        build(clash, directions=5)


def test_control_and_exit_distribution_agree_with_the_nodes(small):
    q = int(np.argmax(small.node_offsets[1:] - small.node_offsets[:-1]))
    for t in small.actions(q):
        nodes = small.chain_nodes(q)
        assert np.array_equal(small.control(q, t, nodes), small.directions[small.node_policy(q, t)])
        assert np.allclose(np.hypot(*small.control(q, t, nodes).T), small.workspace.robot.umax)
        at_nodes = small.exit_distribution(q, t, nodes, refine=False)
        dist = small.exit_distribution(q, t, nodes + 1e-7, refine=False)
        exits = small.node_exits(q, t)
        nb = small.triangulation.neighbors[q]
        for e in range(3):
            succ = int(nb[e]) if nb[e] >= 0 else small.failure
            expected = exits[:, [k for k in range(3) if (int(nb[k]) if nb[k] >= 0 else small.failure) == succ]].sum(1)
            assert np.array_equal(at_nodes[succ], expected)  # a chain state keeps its own value
            # off the nodes: linear interpolation (nearly the node value next to a node) except closer
            # than h to an edge, where the boundary-layer profile is used
            far = _distance_to_edges(small.triangles[q], nodes).min(axis=1) >= small.options["h"]
            assert np.allclose(dist[succ][far], expected[far], atol=1e-4)
        # on an edge the exit is certain
        corners = small.triangles[q]
        mid = 0.5 * (corners[0] + corners[1])
        on_edge = small.exit_distribution(q, t, mid[None, :])
        succ0 = int(nb[0]) if nb[0] >= 0 else small.failure
        assert on_edge[succ0][0] == pytest.approx(1.0)


def _distance_to_edges(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    from bmdp_mc.abstraction.montecarlo import edge_frames

    normal, offset = edge_frames(corners)
    return points @ normal.T - offset


def test_save_load_round_trip_is_bitwise(small, tmp_path):
    path = tmp_path / "a.npz"
    small.save(path)
    back = load(path)
    assert back.options == small.options and back.seconds == small.seconds
    assert back.workspace.to_dict() == small.workspace.to_dict()
    for name in ("node_offsets", "nodes", "choice_edge", "choice_node_offsets", "policy", "exits"):
        a, b = getattr(small, name), getattr(back, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
    for name in ("choice_offsets", "branch_offsets", "successors", "lower", "upper", "choice_actions"):
        assert getattr(small.imdp, name).tobytes() == getattr(back.imdp, name).tobytes(), name
    assert back.imdp.action_names == small.imdp.action_names and back.imdp.initial == small.imdp.initial
    assert {k: v.tolist() for k, v in back.imdp.labels.items()} == {k: v.tolist() for k, v in small.imdp.labels.items()}
    for name in ("vertices", "triangles", "neighbors", "region"):
        assert getattr(small.triangulation, name).tobytes() == getattr(back.triangulation, name).tobytes()
    q = 3
    t = small.actions(q)[0]
    pts = small.chain_nodes(q)[:5] + 0.01
    assert np.array_equal(small.control(q, t, pts), back.control(q, t, pts))


def test_bad_files_raise_abstraction_file_error(small, tmp_path):
    good = tmp_path / "good.npz"
    small.save(good)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:5000])
    text = tmp_path / "text.npz"
    text.write_text("not an archive")
    with np.load(good, allow_pickle=False) as data:
        members = {k: data[k] for k in data.files}
    other = tmp_path / "other.npz"
    np.savez(other, **{**members, "format": np.array("bmdp_mc-abstraction/999")})
    missing = tmp_path / "missing.npz"
    np.savez(missing, **{k: v for k, v in members.items() if k != "chain_exits"})
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, **{**members, "meta": np.array([{"a": 1}], dtype=object)})
    for path, message in [
        (truncated, "not an abstraction file"),
        (text, "not an .npz archive"),
        (other, "format 'bmdp_mc-abstraction/999'"),
        (missing, "missing member 'chain_exits'"),
        (pickled, "abstraction file"),
        (tmp_path / "absent.npz", "no such file"),
    ]:
        with pytest.raises(AbstractionFileError, match=message):
            load(path)


def test_same_result_for_one_and_two_jobs(small, small_file):
    two = build(small_file, density=300, jobs=2)
    assert two.num_triangles > 24  # more than one batch, so the processes really split the work
    for name in ("nodes", "policy", "exits"):
        assert getattr(two, name).tobytes() == getattr(small, name).tobytes()
    for name in ("successors", "lower", "upper"):
        assert getattr(two.imdp, name).tobytes() == getattr(small.imdp, name).tobytes()


def test_monte_carlo_agrees_with_the_chain_at_nodes(small):
    """Paths of the SDE under the local controller, started at chain nodes, leave through each
    successor with the chain's probability: |f - p| within 4 standard errors plus the chain's
    discretisation error, which the validation measures below 0.02 at this density (h = 0.058)."""
    rng = np.random.default_rng(11)
    paths = 1500
    gaps = []
    for q in (0, 7, 19, 33):
        t = small.actions(q)[0]
        nodes = small.chain_nodes(q)
        start = nodes[len(nodes) // 3]
        check = check_pair(small, q, t, start, paths=paths, dt=1e-3, rng=rng)
        assert check.unexited == 0
        for p, f in zip(check.predicted, check.frequency):
            assert abs(p - f) <= 4 * np.sqrt(max(p * (1 - p), 1 / paths) / paths) + 0.02
        gaps.append(check.gap)
    assert max(gaps) < 0.05


def test_monte_carlo_agrees_with_the_refined_prediction_near_edges(small):
    """Within h of an edge (no chain node there; a boundary layer thinner than h) the locally refined
    chain predicts the simulated exit frequencies: |f - p| within 4 standard errors plus 0.02."""
    from bmdp_mc.abstraction.montecarlo import edge_frames

    rng = np.random.default_rng(5)
    paths = 1500
    h = small.options["h"]
    for q, depth in ((2, 0.1), (11, 0.3), (25, 0.6)):
        t = small.actions(q)[-1]
        corners = small.triangles[q]
        normal, offset = edge_frames(corners)
        start = 0.5 * (corners[1] + corners[2]) + depth * h * normal[1]
        check = check_pair(small, q, t, start, paths=paths, dt=1e-3, rng=rng)
        for p, f in zip(check.predicted, check.frequency):
            assert abs(p - f) <= 4 * np.sqrt(max(p * (1 - p), 1 / paths) / paths) + 0.02


def test_validate_report_and_cli(small, small_file, tmp_path, capsys):
    report = validate(small, pairs=4, paths=300, seed=3, start="node")
    assert report.checks >= 8 and 0 <= report.share_inside <= 1
    assert report.max_gap >= report.mean_gap >= 0
    again = validate(small, pairs=4, paths=300, seed=3, start="node")
    assert again.to_dict()["pairs"] == report.to_dict()["pairs"]  # seeded: reproducible
    # the share over starts far enough from the edges for the intervals' guarantee, separately
    uniform = validate(small, pairs=12, paths=200, seed=4)
    covered = small.options["margin"] + 1 / small.options["strip_factor"]
    assert uniform.covered_distance == covered
    far = [p for p in uniform.pairs if p.edge_distance >= covered]
    assert 0 < len(far) < len(uniform.pairs)
    assert uniform.checks_beyond == sum(len(p.inside) for p in far)
    assert uniform.share_inside_beyond == np.mean([b for p in far for b in p.inside])
    h = small.options["h"]
    for p in uniform.pairs:
        corners = small.triangles[p.triangle]
        x = np.array(p.start)
        d = min(abs((b - a)[0] * (x - a)[1] - (b - a)[1] * (x - a)[0]) / np.linalg.norm(b - a)
                for a, b in zip(corners, np.roll(corners, -1, axis=0)))
        assert abs(p.edge_distance - d / h) < 1e-9

    out = tmp_path / "small.npz"
    assert main(["abstract", str(small_file), "-o", str(out), "--density", "150", "--jobs", "1"]) == 0
    line = capsys.readouterr().out
    assert "triangles" in line and "actions" in line and "transitions" in line and " s" in line
    assert load(out).imdp.num_states == small.imdp.num_states
    status = main(["validate", str(out), "--pairs", "3", "--paths", "200", "--json", "--max-gap", "1"])
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] == (status == 0) and len(data["pairs"]) == 3
    assert main(["validate", str(tmp_path / "nothing.npz")]) == 2
    assert "no such file" in capsys.readouterr().err
