"""The chain's states near the edges of a triangle, on a finer lattice, and the intervals over them.

Within about one lattice spacing ``h`` of an edge the exit probabilities have a boundary layer the
coarse chain of :mod:`.chain` does not resolve (its nodes there misjudge hitting the edge by up to
~0.15 at ``sigma = 0.1``, ``umax = 1``, ``h = 0.037``), and where its nodes happen to lie relative
to an edge depends on the lattice's alignment. In the *strip*, the points less than ``WIDTH * h``
from an edge, the chain therefore has the nodes of a lattice ``FACTOR`` times finer instead (same
origin and frame, so it contains the coarse lattice): the same control directions and exponentially
fitted rates, the local controller's control (that of the coarse lattice point nearest to the node,
as :meth:`~bmdp_mc.abstraction.model.Abstraction.policy_at`), arms shortened to end on an edge (an
exit there), and arms that end at a fine lattice point outside the strip take the coarse chain's
values there, bilinear in the four surrounding coarse nodes. One band LU solve per choice (the strip's
nodes in reverse Cuthill-McKee order, a band of about 20).

The interval of a successor (:func:`choice_intervals`) is the [min, max] of its exit probability over
the chain's states at least ``margin`` from every edge: the coarse nodes outside the strip and the
strip's nodes from ``margin`` on. Exit probabilities solve an elliptic equation without sources, so
(maximum principle) their extremes over the points at least ``m`` from the edges lie on the set at
distance exactly ``m``; the strip's nodes from ``margin`` to ``margin + h / FACTOR`` sample that set,
so the intervals bound the exit probabilities of every start point at least ``margin + h / FACTOR``
from the edges, up to the chain's discretisation error. Closer to an edge the exit probability
through it tends to 1 (a diffusion started on an edge leaves through it at once), so no non-trivial
interval covers every start point: ``margin`` sets the trade-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .chain import (
    LATTICE_VECTORS, _barycentric, direction_table, fitted_rates, lattice_frame, lattice_subset, nearest_in_table,
    node_table, to_lattice,
)
from .controllers import absorbing_solve
from .intervals import node_intervals
from .montecarlo import edge_frames

__all__ = [
    "FACTOR", "WIDTH", "MARGIN", "Strip", "boundary_strip", "strip_exits", "choice_intervals", "edge_distance",
    "triangle_intervals",
]

#: Refinement factor of the strip's lattice.
FACTOR = 3
#: Width of the strip in coarse lattice spacings (the coarse values are accurate beyond it).
WIDTH = 1.5
#: Default margin, in coarse lattice spacings: the intervals cover start points this far from the edges.
MARGIN = 1.0 / 16.0


@dataclass(frozen=True, eq=False)
class Strip:
    """The action-independent part of a triangle's strip chain.

    ``points`` (m, 2) world coordinates of the strip's nodes and ``dist`` (m,) their distance to the
    nearest edge; per node and used lattice vector ``v`` (``vectors``, indices into
    :data:`~bmdp_mc.abstraction.chain.LATTICE_VECTORS`): ``target[i, v]`` a strip node (< m), an exit
    through edge ``e`` (``m + e``) or inner point ``j`` (``m + 3 + j``), and ``frac[i, v]`` the arm
    length in units of the vector. Inner point ``j`` takes ``weights[j] @ coarse_values[corners[j]]``.
    """

    points: np.ndarray
    dist: np.ndarray
    vectors: np.ndarray
    target: np.ndarray
    frac: np.ndarray
    corners: np.ndarray
    weights: np.ndarray
    h: float

    @property
    def size(self) -> int:
        """Number of strip nodes."""
        return len(self.points)


def edge_distance(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(m,) distance of each of the (m, 2) points to the nearest edge of the triangle ``corners``."""
    normal, offset = edge_frames(np.asarray(corners, dtype=float))
    return (np.asarray(points, dtype=float).reshape(-1, 2) @ normal.T - offset).min(axis=1)


def boundary_strip(
    corners: np.ndarray,
    node_index: tuple[np.ndarray, np.ndarray],
    *,
    h: float,
    directions: int,
    origin: tuple[float, float] = (0.0, 0.0),
    angle: float = 0.0,
    factor: int = FACTOR,
    width: float = WIDTH,
) -> Strip:
    """The strip chain's geometry on the triangle ``corners`` (3, 2) whose coarse lattice (spacing
    ``h``) has the node table ``node_index = (lo, index)``: the coarse node nearest to each coarse
    lattice point of the bounding box, ``index[i - lo[0], j - lo[1]]``."""
    hf = h / factor
    rot = lattice_frame(angle)
    org = np.asarray(origin, dtype=float)
    local = to_lattice(corners, h=hf, origin=org, angle=angle)
    g, c0 = _barycentric(local)
    vectors = np.unique(direction_table(directions))

    def world(ij: np.ndarray) -> np.ndarray:
        return org + (ij * hf) @ rot.T

    ij, target, frac, inner = lattice_subset(
        g[[2, 0, 1]], c0[[2, 0, 1]], np.floor(local.min(axis=0)).astype(np.int64),
        np.ceil(local.max(axis=0)).astype(np.int64), LATTICE_VECTORS[vectors],
        keep=lambda points: edge_distance(corners, world(points)) < width * h,
    )
    m = len(ij)
    # number the strip's nodes for a narrow band (reverse Cuthill-McKee on the arms of all directions)
    rows, cols = np.nonzero(target < m)
    graph = csr_matrix((np.ones(len(rows)), (rows, target[rows, cols])), shape=(m, m))
    order = reverse_cuthill_mckee((graph + graph.T).tocsr(), symmetric_mode=True)
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m)
    ij, target, frac = ij[order], target[order], frac[order]
    target = np.where(target < m, rank[np.minimum(target, m - 1)], target)
    points = world(ij)
    # keep the inner points some arm ends at, renumbered in order
    used = np.unique(target[target >= m + 3]) - (m + 3)
    renumber = np.zeros(len(inner) + m + 3, dtype=np.int64)
    renumber[used + m + 3] = m + 3 + np.arange(len(used))
    target = np.where(target >= m + 3, renumber[np.minimum(target, len(renumber) - 1)], target)
    inner = inner[used]
    # bilinear interpolation of the coarse values at the inner points
    lo, index = node_index
    base = np.floor_divide(inner, factor)
    rest = (inner - base * factor) / factor
    shape = np.array(index.shape)
    cells, weights = [], []
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        at = np.clip(base + (dx, dy) - lo, 0, shape - 1)
        cells.append(index[at[:, 0], at[:, 1]])
        weights.append((rest[:, 0] if dx else 1 - rest[:, 0]) * (rest[:, 1] if dy else 1 - rest[:, 1]))
    return Strip(
        points=points, dist=edge_distance(corners, points), vectors=vectors, target=target, frac=frac,
        corners=np.stack(cells, axis=1), weights=np.stack(weights, axis=1), h=hf,
    )


def strip_exits(
    strip: Strip, policy: np.ndarray, coarse_exits: np.ndarray, *, directions: int, sigma: float, umax: float
) -> np.ndarray:
    """(m, 3) probability of leaving the triangle through each local edge from each strip node, under
    the direction indices ``policy`` (m,) at the strip's nodes, given the coarse nodes' (N, 3) exits."""
    m = strip.size
    if m == 0:
        return np.zeros((0, 3))
    table = direction_table(directions)
    column = np.searchsorted(strip.vectors, table[policy])  # (m, 4)
    rows = np.arange(m)[:, None]
    dest = strip.target[rows, column]
    length = strip.h * np.hypot(*LATTICE_VECTORS[table[policy, 0]].T)
    rates = fitted_rates(strip.frac[rows, column] * length[:, None], sigma, umax)
    prob = rates / rates.sum(axis=1, keepdims=True)
    inner = np.einsum("jk,jke->je", strip.weights, coarse_exits[strip.corners])
    known = np.concatenate([np.eye(3), inner])  # values at exits and inner points
    beyond = dest >= m
    rhs = np.einsum("ik,ike->ie", np.where(beyond, prob, 0.0), known[np.where(beyond, dest - m, 0)])
    r, c = np.nonzero(~beyond)
    return absorbing_solve(r, dest[r, c], prob[r, c], rhs)


def choice_intervals(
    node_dist: np.ndarray,
    node_exits: np.ndarray,
    strip: Strip,
    exits: np.ndarray,
    edge_successors: np.ndarray,
    *,
    margin: float,
    width: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Successors and [lo, hi] of one choice over its states at least ``margin`` from every edge
    (lengths): coarse nodes at least ``width`` away and strip nodes from ``margin`` on."""
    rows = np.concatenate([node_exits[node_dist >= width], exits[strip.dist >= margin]])
    if len(rows) == 0:  # a triangle too small for the margin: every state
        rows = np.concatenate([node_exits, exits])
    return node_intervals(rows, edge_successors)


def triangle_intervals(
    corners: np.ndarray,
    nodes: np.ndarray,
    choices: list[tuple[np.ndarray, np.ndarray]],
    edge_successors: np.ndarray,
    *,
    h: float,
    directions: int,
    sigma: float,
    umax: float,
    margin: float,
    origin: tuple[float, float] | np.ndarray = (0.0, 0.0),
    angle: float = 0.0,
    factor: int = FACTOR,
    width: float = WIDTH,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(successors, lo, hi) of each choice of a triangle, given its coarse ``nodes`` (N, 2) and per
    choice the nodes' (N,) direction indices and (N, 3) exits; ``margin`` and ``width`` in lattice
    spacings ``h``."""
    frame = {"h": h, "origin": origin, "angle": angle}
    table = node_table(nodes, corners, **frame)
    strip = boundary_strip(corners, table, directions=directions, factor=factor, width=width, **frame)
    lookup = nearest_in_table(table, strip.points, **frame)  # the coarse node whose control each strip node takes
    node_dist = edge_distance(corners, nodes)
    return [
        choice_intervals(
            node_dist, exits, strip, strip_exits(strip, policy[lookup], exits, directions=directions, sigma=sigma, umax=umax),
            edge_successors, margin=margin * h, width=width * h,
        )
        for policy, exits in choices
    ]
