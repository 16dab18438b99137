"""The chain's finer states near the edges (the strip) and the intervals over the states beyond the margin."""

from __future__ import annotations

import numpy as np
import pytest

from bmdp_mc.abstraction import build, load
from bmdp_mc.abstraction.boundary import FACTOR, MARGIN, WIDTH, boundary_strip, edge_distance, strip_exits
from bmdp_mc.abstraction.build import AbstractionError
from bmdp_mc.abstraction.refine import refined_exits
from bmdp_mc.abstraction.validate import random_point
from bmdp_mc.cli import main



def _strip(a, q, t):
    o = a.options
    strip = boundary_strip(a.triangles[q], a.node_table(q), h=o["h"], directions=o["directions"], origin=o["origin"])
    exits = strip_exits(strip, a.policy_at(q, t, strip.points), a.node_exits(q, t), directions=o["directions"],
                        sigma=0.1, umax=1.0)
    return strip, exits


def test_strip_covers_the_band_near_the_edges_with_a_finer_lattice(small):
    h = small.options["h"]
    for q in (0, 13, 40):
        strip, exits = _strip(small, q, small.actions(q)[0])
        assert np.all((strip.dist > 0) & (strip.dist < WIDTH * h))
        assert np.allclose(strip.dist, edge_distance(small.triangles[q], strip.points))
        # FACTOR^2 times the coarse density in the band
        nodes = small.chain_nodes(q)
        coarse = np.count_nonzero(edge_distance(small.triangles[q], nodes) < WIDTH * h)
        assert 0.6 * FACTOR**2 * coarse < strip.size < 1.6 * FACTOR**2 * coarse
        assert strip.dist.min() < h / FACTOR  # nodes right next to the edges, which the coarse lattice lacks
        assert np.all(exits >= -1e-12) and np.allclose(exits.sum(axis=1), 1.0, atol=1e-9)


def test_strip_agrees_with_a_finer_locally_refined_chain(small):
    """Two discretisations of the same exit problem: the strip (3x finer, coarse values 1.5 h in) and
    the per-point refined chain (16x finer, coarse values 3 h away). Measured here: max 0.035, mean
    0.003 over 24 strip nodes."""
    rng = np.random.default_rng(0)
    gaps = []
    for q in range(0, small.num_triangles, 5):
        t = small.actions(q)[0]
        strip, exits = _strip(small, q, t)
        for i in rng.choice(strip.size, 2, replace=False):
            gaps.append(np.abs(refined_exits(small, q, t, strip.points[i], factor=16) - exits[i]).max())
    assert max(gaps) < 0.05 and np.mean(gaps) < 0.01


def test_intervals_bound_the_exit_probabilities_beyond_the_margin(small):
    """Maximum principle: from any start point at least margin + h / FACTOR from the edges the chain's
    prediction (an independent refined computation near edges) lies inside [lo, hi]."""
    rng = np.random.default_rng(1)
    h = small.options["h"]
    checked, excess = 0, []
    for _ in range(150):
        q = int(rng.integers(small.num_triangles))
        acts = small.actions(q)
        t = acts[int(rng.integers(len(acts)))]
        x = random_point(small.triangles[q], rng)
        if edge_distance(small.triangles[q], x[None])[0] < (MARGIN + 1 / FACTOR) * h:
            continue
        intervals = small.intervals(q, t)
        for s, p in small.exit_distribution(q, t, x[None]).items():
            lo, hi = intervals.get(s, (0.0, 0.0))
            excess.append(max(lo - p[0], p[0] - hi, 0.0))
        checked += 1
    assert checked > 90
    assert max(excess) < 1e-6


def test_a_larger_margin_gives_nested_intervals(small_file):
    wide = build(small_file, density=300, jobs=1, margin=0.0)
    narrow = build(small_file, density=300, jobs=1, margin=1.0)
    assert wide.options["margin"] == 0.0 and narrow.options["margin"] == 1.0
    tighter = 0
    for q in range(wide.num_triangles):
        for t in wide.actions(q):
            w, n = wide.intervals(q, t), narrow.intervals(q, t)
            assert set(n) <= set(w)
            for s, (lo, hi) in n.items():
                assert w[s][0] <= lo and hi <= w[s][1]
                tighter += (w[s][0] < lo) + (hi < w[s][1])
    assert tighter > 0


def test_margin_errors_and_cli_option(small_file, tmp_path, capsys):
    for bad in (-0.1, WIDTH, float("nan"), "1"):
        with pytest.raises(AbstractionError, match="margin"):
            build(small_file, density=300, jobs=1, margin=bad)
    out = tmp_path / "m.npz"
    assert main(["abstract", str(small_file), "-o", str(out), "--density", "150", "--margin", "0.25", "--jobs", "1"]) == 0
    capsys.readouterr()
    assert load(out).options["margin"] == 0.25
