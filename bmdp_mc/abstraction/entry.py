"""Entry states: where the robot entered a triangle, the switching rule, and the landing intervals.

**Switching rule.** The controller of triangle ``q`` stays in charge while the robot is in the
*domain* of ``q``: the triangle with each edge to a free neighbour pushed outwards by the switching
depth ``delta`` (edges on the free-space boundary stay where they are),
``D_q = {x : d_k(x) > -delta_k}``, ``d_k`` the signed distance to the line of edge ``k`` (positive
inside ``q``), ``delta_k = delta`` for an edge with a neighbour, ``0`` on the boundary. When the robot
leaves ``D_q`` through side ``k`` at a point ``x``:

* ``x`` outside the free space: failure;
* ``k`` leads to the neighbour ``q_k`` and ``x`` lies in ``D_{q_k}``: ``q_k`` takes over. ``x`` is then
  ``delta`` deep inside ``q_k`` (on its *entry line* of that edge), so it must travel ``2 delta``
  back to hand the robot back: a hysteresis;
* otherwise (a corner zone: ``x`` is past the end of the shared edge, outside ``D_{q_k}``, or past
  the end of a boundary edge in free space): the abstraction does not say which state comes next;
  this outcome is the *unresolved* successor ``U``, counted as failure by every lower bound and as
  acceptance by every upper bound.

The DFA reads the region of each triangle that takes over (the triangles in charge, in order).

**Entry states.** A state is ``(q, e, s)``: the robot has just been handed to ``q`` across its edge
``e`` at a point of the entry line of ``e`` whose position along ``e`` lies in segment ``s``. The
segments of an edge are graded geometrically towards its end points (a robot entering near a corner
can leave through the adjacent edge almost surely, so those states must be small), symmetrically,
so both triangles of an edge number the same segments. The start point has a state of its own.

**Intervals.** For each (triangle, action) the chain on a lattice :data:`FACTOR` times finer than the
controllers' lattice covers ``D_q`` (points outside the free space are failure); one band LU
factorisation with one right-hand side per successor column (every entry segment of every
neighbour, failure, ``U``) gives every node's *landing distribution*. The interval of a successor
for an entry state is ``[min, max]`` of its column over the fine nodes within one fine spacing of the
state's part of the entry line. Successors whose largest probability is below :data:`PRUNE` are
merged into ``U`` (their interval sums added), which keeps the model small and is sound for both
bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from scipy.sparse import csc_matrix, identity
from scipy.sparse.linalg import splu

from .chain import LATTICE_VECTORS, direction_table, fitted_rates, lattice_subset, to_lattice
from .montecarlo import edge_frames

__all__ = [
    "DELTA", "FACTOR", "FIRST", "RATIO", "PRUNE", "domain_planes", "domain_corners", "edge_breaks",
    "segment_of", "TriangleGeometry", "FineLattice", "fine_lattice", "landing_columns", "Landing", "landing_solve",
    "entry_samples", "start_samples", "state_intervals",
]

#: Switching depth in lattice spacings ``h``.
DELTA = 0.5
#: Refinement factor of the landing chain's lattice over the controllers' lattice.
FACTOR = 3
#: First segment boundary from each end of an edge, in lattice spacings ``h``.
FIRST = 1.0
#: Growth of the segment lengths from the ends of an edge towards its middle.
RATIO = 2.0
#: Successors below this largest probability are merged into the unresolved successor.
PRUNE = 1e-7


def domain_planes(corners: np.ndarray, interior: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """Inward unit normals (3, 2) and offsets (3,) of the domain: ``x`` is inside when
    ``x @ n[k] - c[k] > 0`` for every side ``k`` (edge ``k`` pushed out by ``delta`` where ``interior[k]``)."""
    normal, offset = edge_frames(np.asarray(corners, dtype=float))
    return normal, offset - np.where(interior, delta, 0.0)


def domain_corners(corners: np.ndarray, interior: np.ndarray, delta: float) -> np.ndarray:
    """(3, 2) corners of the domain, counter-clockwise: corner ``k`` joins sides ``k - 1`` and ``k``."""
    normal, offset = domain_planes(corners, interior, delta)
    out = np.empty((3, 2))
    for k in range(3):
        a = np.stack([normal[k - 1], normal[k]])
        out[k] = np.linalg.solve(a, np.array([offset[k - 1], offset[k]]))
    return out


def edge_breaks(length: float, h: float, *, first: float = FIRST, ratio: float = RATIO) -> np.ndarray:
    """Interior segment boundaries of an edge of ``length``, as distances from its first end: graded
    ``first h, first h ratio, ...`` from each end, symmetric (so the same for both directions)."""
    ends = []
    b = first * h
    while b <= length / (2.0 + ratio):
        ends.append(b)
        b *= ratio
    return np.array(ends + [length - e for e in reversed(ends)])


def segment_of(t: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Segment index of positions ``t`` along an edge (values below 0 or above the length included in
    the end segments)."""
    return np.searchsorted(breaks, t, side="right")


@dataclass(frozen=True)
class TriangleGeometry:
    """What the landing chain of one triangle needs to know about it and its neighbours.

    ``corners`` (3, 2); ``interior`` (3,) whether each edge has a free neighbour; ``breaks[k]`` the
    segment boundaries of edge ``k`` (from corner ``k``); ``first_state[k]`` the state number of
    segment 0 *as numbered by the neighbour* (the neighbour numbers from its own corner, i.e. from
    corner ``k + 1`` of this triangle), -1 without neighbour; ``neighbour_planes[k]`` the neighbour's
    domain planes (normals (3, 2), offsets (3,)) or None.
    """

    corners: np.ndarray
    interior: np.ndarray
    breaks: tuple[np.ndarray, np.ndarray, np.ndarray]
    first_state: np.ndarray
    neighbour_planes: tuple


@dataclass(frozen=True, eq=False)
class FineLattice:
    """The action-independent part of a triangle's landing chain: the ``points`` (m, 2) of the fine
    lattice inside the domain and in the free space; per node and used lattice vector ``v``
    (``vectors``): ``target[i, v]`` a node (< m), a side exit ``m + k`` or a lattice point outside
    the free space ``>= m + 3`` (failure), ``frac`` the arm length in units of the vector, ``ends``
    (m, V, 2) the arm end points."""

    points: np.ndarray
    vectors: np.ndarray
    target: np.ndarray
    frac: np.ndarray
    ends: np.ndarray
    h: float

    @property
    def size(self) -> int:
        """Number of nodes."""
        return len(self.points)


def fine_lattice(domain: np.ndarray, free: object, *, h: float, directions: int, origin: np.ndarray,
                 factor: int = FACTOR) -> FineLattice:
    """The :class:`FineLattice` (spacing ``h / factor``, the same origin) of the convex ``domain``
    (3, 2) without the points outside the free-space polygon ``free``."""
    hf = h / factor
    org = np.asarray(origin, dtype=float)
    local = to_lattice(domain, h=hf, origin=org)
    normal, offset = edge_frames(local)
    vectors = np.unique(direction_table(directions))

    def keep(ij: np.ndarray) -> np.ndarray:
        p = org + ij * hf
        return shapely.contains_xy(free, p[:, 0], p[:, 1])

    ij, target, frac, _ = lattice_subset(
        normal, -offset, np.floor(local.min(axis=0)).astype(np.int64), np.ceil(local.max(axis=0)).astype(np.int64),
        LATTICE_VECTORS[vectors], keep=keep,
    )
    points = org + ij * hf
    return FineLattice(points=points, vectors=vectors, target=target, frac=frac,
                       ends=points[:, None, :] + frac[..., None] * (LATTICE_VECTORS[vectors] * hf)[None], h=hf)


def landing_columns(geom: TriangleGeometry, free: object, side: np.ndarray, points: np.ndarray,
                    failure: int, unresolved: int) -> np.ndarray:
    """(m,) successor state of a robot leaving the domain through ``side`` (m,) at ``points`` (m, 2):
    a neighbour's entry state, ``failure`` or ``unresolved`` (see the module docstring)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.full(len(pts), unresolved, dtype=np.int64)
    ok = shapely.contains_xy(free, pts[:, 0], pts[:, 1])
    out[~ok] = failure
    c = geom.corners
    for k in range(3):
        sel = np.flatnonzero(ok & (side == k))
        if not len(sel) or not geom.interior[k]:
            continue
        normal, offset = geom.neighbour_planes[k]
        inside = (pts[sel] @ normal.T - offset).min(axis=1) > 0.0
        a, b = c[k], c[(k + 1) % 3]
        length = float(np.hypot(*(b - a)))
        t = (pts[sel] - a) @ (b - a) / length
        seg = segment_of(t, geom.breaks[k])
        count = len(geom.breaks[k]) + 1
        out[sel[inside]] = geom.first_state[k] + (count - 1 - seg[inside])
    return out


@dataclass(frozen=True, eq=False)
class Landing:
    """The landing distribution of one (triangle, action): at the fine nodes ``points`` (m, 2),
    ``probs`` (m, C) over the successor states ``columns``."""

    points: np.ndarray
    columns: np.ndarray
    probs: np.ndarray


def landing_solve(
    fine: FineLattice, geom: TriangleGeometry, free: object, policy: np.ndarray, *, directions: int, sigma: float,
    umax: float, failure: int, unresolved: int,
) -> Landing:
    """The landing distribution of every fine node under the direction indices ``policy`` (m,): one
    sparse LU factorisation, one right-hand side per successor state."""
    m = fine.size
    table = direction_table(directions)
    column = np.searchsorted(fine.vectors, table[policy])  # (m, 4)
    rows = np.arange(m)[:, None]
    dest = fine.target[rows, column]
    length = fine.h * np.hypot(*LATTICE_VECTORS[table[policy, 0]].T)
    rates = fitted_rates(fine.frac[rows, column] * length[:, None], sigma, umax)
    prob = rates / rates.sum(axis=1, keepdims=True)
    li, lj = np.nonzero(dest >= m)
    d = dest[li, lj]
    at_side = d < m + 3
    succ = np.full(len(d), failure, dtype=np.int64)
    succ[at_side] = landing_columns(geom, free, d[at_side] - m, fine.ends[li[at_side], column[li[at_side], lj[at_side]]],
                                    failure, unresolved)
    columns, which = np.unique(succ, return_inverse=True)
    rhs = np.zeros((m, len(columns)))
    np.add.at(rhs, (li, which), prob[li, lj])
    r, c = np.nonzero(dest < m)
    system = identity(m, format="csc") - csc_matrix((prob[r, c], (r, dest[r, c])), shape=(m, m))
    return Landing(points=fine.points, columns=columns, probs=splu(system, permc_spec="MMD_AT_PLUS_A").solve(rhs))


def entry_samples(chain: Landing, corners: np.ndarray, edge: int, lo: float, hi: float, delta: float,
                  hf: float) -> np.ndarray:
    """Indices of the fine nodes within one fine spacing of the entry line of ``edge`` (``delta``
    inside it) whose position along the edge lies within ``[lo, hi]`` widened by half a spacing."""
    normal, offset = edge_frames(corners)
    d = chain.points @ normal[edge] - offset[edge]
    a, b = corners[edge], corners[(edge + 1) % 3]
    length = float(np.hypot(*(b - a)))
    t = (chain.points - a) @ (b - a) / length
    pick = (np.abs(d - delta) <= hf) & (t >= lo - 0.5 * hf) & (t <= hi + 0.5 * hf)
    return np.flatnonzero(pick)


def start_samples(chain: Landing, point: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the landing chain's nodes within ``radius`` of ``point`` (at least the nearest one)."""
    gap = np.hypot(*(chain.points - np.asarray(point, dtype=float)).T)
    near = np.flatnonzero(gap <= radius)
    return near if len(near) else np.array([int(np.argmin(gap))])


def state_intervals(columns: np.ndarray, probs: np.ndarray, rows: np.ndarray, unresolved: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(successors, lo, hi) over the fine nodes ``rows``: min/max per column, columns whose max is
    below :data:`PRUNE` merged into ``unresolved`` (lower and upper bounds summed)."""
    p = probs[rows]
    total = p.sum(axis=1)
    if np.any(np.abs(total - 1.0) > 1e-9):
        raise ArithmeticError(f"a landing distribution sums to {float(total[np.argmax(np.abs(total - 1))])!r}, not 1")
    p = np.clip(p, 0.0, 1.0)
    lo, hi = p.min(axis=0), p.max(axis=0)
    small = (hi < PRUNE) | (columns == unresolved)
    keep = ~small & (hi > 0.0)
    succ, lo_k, hi_k = columns[keep], lo[keep], hi[keep]
    u_hi = float(np.minimum(p[:, small].sum(axis=1).max(initial=0.0), 1.0)) if small.any() else 0.0
    if u_hi > 0.0:
        u_lo = float(p[:, small].sum(axis=1).min())
        order = np.searchsorted(succ, unresolved)
        succ = np.insert(succ, order, unresolved)
        lo_k = np.insert(lo_k, order, u_lo)
        hi_k = np.insert(hi_k, order, u_hi)
    return succ, lo_k, hi_k
