"""The per-triangle chain, the local controllers and the exit simulator, on triangles built from coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from bmdp_mc.abstraction.chain import LATTICE_VECTORS, bernoulli, direction_vectors, triangle_chain
from bmdp_mc.abstraction.controllers import TIME_WEIGHT, solve_batch
from bmdp_mc.abstraction.montecarlo import edge_frames, simulate_local_exits

SIGMA, UMAX = 0.1, 1.0
D = 0.5 * SIGMA**2


def equilateral(side: float = 1.0) -> np.ndarray:
    """Counter-clockwise equilateral triangle centred at the origin."""
    angles = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    return side / np.sqrt(3) * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def controllers(corners, h, *, sigma=SIGMA, origin=(0.0, 0.0), directions=8, targets=(0, 1, 2)):
    chain = triangle_chain(corners, h=h, sigma=sigma, umax=UMAX, directions=directions, origin=origin)
    out = solve_batch(
        [corners], [chain], [list(targets)], time_cost=TIME_WEIGHT * UMAX / h, diffusion=0.5 * sigma**2, umax=UMAX
    )
    return chain, out


def test_bernoulli_matches_definition_and_limits():
    z = np.array([-30.0, -2.0, -1e-3, 1e-3, 0.5, 3.0, 40.0])
    assert np.allclose(bernoulli(z), z / np.expm1(z), rtol=1e-12)
    assert bernoulli(np.array([0.0]))[0] == 1.0
    big = bernoulli(np.array([-1e4, 1e4]))
    assert np.isfinite(big).all() and big[0] == pytest.approx(1e4) and big[1] == 0.0


def test_chain_is_locally_consistent_at_interior_nodes():
    """Mean jump per unit holding time is the control exactly; the covariance is sigma^2 across the
    drift and between sigma^2 and sigma^2 + |e| h umax along it (the fitted scheme's O(h) term)."""
    h = 0.05
    chain = triangle_chain(equilateral(3.0), h=h, sigma=SIGMA, umax=UMAX, directions=16)
    n = chain.size
    interior = (chain.dest < n).all(axis=(1, 2))
    assert interior.sum() > 100
    dirs = direction_vectors(16)
    for k in range(16):
        i = np.flatnonzero(interior)
        jumps = chain.nodes[chain.dest[i, k]] - chain.nodes[i, None, :]  # (m, 4, 2)
        p = chain.prob[i, k]
        mean = np.einsum("mj,mjd->md", p, jumps) / chain.hold[i, k, None]
        assert np.allclose(mean, UMAX * dirs[k], atol=1e-9)
        e, f = dirs[k], np.array([-dirs[k][1], dirs[k][0]])
        var_f = np.einsum("mj,mj->m", p, (jumps @ f) ** 2) / chain.hold[i, k]
        var_e = np.einsum("mj,mj->m", p, (jumps @ e) ** 2) / chain.hold[i, k]
        length = h * np.hypot(*LATTICE_VECTORS[k])
        assert np.allclose(var_f, SIGMA**2, rtol=1e-9)
        assert np.all(var_e >= SIGMA**2 * (1 - 1e-9)) and np.all(var_e <= SIGMA**2 + length * UMAX * (1 + 1e-9))


def test_fitted_rates_annihilate_the_exponential_along_the_drift():
    """Exponential fitting: the generator kills exp(-umax s / D), s the coordinate along the drift."""
    h = 0.04
    chain = triangle_chain(equilateral(2.0), h=h, sigma=SIGMA, umax=UMAX, directions=8)
    n = chain.size
    interior = np.flatnonzero((chain.dest < n).all(axis=(1, 2)))
    dirs = direction_vectors(8)
    for k in range(8):
        s = (chain.nodes[chain.dest[interior, k]] - chain.nodes[interior, None, :]) @ dirs[k]
        generator = (chain.prob[interior, k] * np.expm1(-UMAX * s / D)).sum(axis=1)
        assert np.abs(generator).max() < 1e-9


@pytest.mark.parametrize("corners", [equilateral(1.0), np.array([[0.0, 0.0], [1.2, 0.1], [0.3, 0.9]])])
def test_vanishing_noise_exits_only_through_the_target_edge(corners):
    """From nodes not hugging a side edge the miss probability vanishes like sigma^2 (the chain's
    transverse rates are proportional to D)."""
    h = 1 / np.sqrt(400)
    normal, offset = edge_frames(corners)
    worst = []
    for sigma in (1e-4, 1e-5):
        chain, out = controllers(corners, h, sigma=sigma)
        dist = chain.nodes @ normal.T - offset
        misses = []
        for edge, (policy, exits) in enumerate(out):
            assert np.allclose(exits.sum(axis=1), 1.0, atol=1e-12)
            away = np.delete(dist, edge, axis=1).min(axis=1) > h / 4
            assert away.sum() > 0.8 * chain.size
            misses.append(1.0 - exits[away, edge].min())
        worst.append(max(misses))
    assert worst[0] < 1e-5
    assert worst[1] < worst[0] / 50


def test_equilateral_edges_differ_only_by_grid_alignment():
    """On a fixed lattice the three edges of an equilateral triangle differ only by where the lattice
    falls: the median node's hit probability of each edge is insensitive to it. The origin is generic so
    that no lattice arm ends exactly on a corner."""
    corners = equilateral(1.0)
    h = 1 / np.sqrt(300)
    origin = h * np.array([0.318, 0.577])

    def hits(edge):
        chain, out = controllers(corners, h, origin=origin, targets=(edge,))
        return out[0][1][:, edge]

    medians = [np.median(hits(k)) for k in range(3)]
    assert max(medians) - min(medians) < 1e-3


def test_controller_prefers_progress_when_probabilities_saturate():
    """Far from the side edges the hit probability is 1 to rounding for many controls; the time
    term must still make the controller head for the target edge (a positive velocity towards it)."""
    corners = equilateral(1.5)
    h = 1 / np.sqrt(400)
    chain, out = controllers(corners, h, sigma=0.02)
    normal, offset = edge_frames(corners)
    dist = chain.nodes @ normal.T - offset
    dirs = direction_vectors(8)
    for edge, (policy, exits) in enumerate(out):
        middle = np.delete(dist, edge, axis=1).min(axis=1) > 0.2
        towards = -(dirs[policy[middle]] @ normal[edge])  # speed towards the target edge
        assert np.all(towards > 0.3)


def test_simulator_matches_the_wall_hitting_probability():
    """A path started at distance d from a wall and driven straight away from it at speed u hits
    the wall with probability exp(-2 u d / sigma^2) (the other edges are far away)."""
    corners = equilateral(20.0)
    normal, offset = edge_frames(corners)
    mid = 0.5 * (corners[0] + corners[1])
    d = 0.01
    start = mid + d * normal[0]
    rng = np.random.default_rng(7)
    paths = 4000
    sample = simulate_local_exits(
        corners, lambda x: np.tile(UMAX * normal[0], (len(x), 1)), np.tile(start, (paths, 1)),
        sigma=SIGMA, dt=1e-3, rng=rng, max_time=0.5,
    )
    hit = np.mean(sample.edge == 0)
    expected = np.exp(-2 * UMAX * d / SIGMA**2)
    assert abs(hit - expected) < 4 * np.sqrt(expected * (1 - expected) / paths)
    assert np.all((sample.edge == 0) | (sample.edge == -1))
