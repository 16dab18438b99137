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
  acceptance by every upper bound. So is a hand-over to ``q_k`` at a point less than ``delta`` inside
  another side of ``D_{q_k}`` (next to a vertex, where the robot could be handed on again at once and
  circle the vertex): ``q_k`` takes over, and the abstraction does not follow it.

The DFA reads the region of each triangle that takes over (the triangles in charge, in order).

**Entry states.** A state is ``(q, e, s)``: the robot has just been handed to ``q`` across its edge
``e`` at a point of the entry line of ``e`` whose position along ``e`` lies in segment ``s``. The
segments of an edge are graded geometrically towards its end points (a robot entering near a corner
can leave through the adjacent edge almost surely, so those states must be small), symmetrically,
so both triangles of an edge number the same segments. The start point has a state of its own.

**Intervals.** For each (triangle, action) the chain on a lattice :data:`FACTOR` times finer than the
controllers' lattice covers ``D_q`` (points outside the free space are failure); one sparse LU
factorisation with one right-hand side per *landing key* gives every node's landing distribution.
A lattice arm that leaves the domain ends at one point of a side, while the robot's exit point is
spread around it by up to about a fine spacing, so an exit is classified at its end point and at the
points :data:`WINDOW` fine spacings to either side along the side: its key is the set of successor
states found (one state, or two or three where a segment boundary, the end of a neighbour's domain or
an obstacle lies within the window). A key's mass counts surely for its state if it has one, and
possibly for each of its states otherwise. The interval of a successor for an entry state is
``[min, max]`` over the fine nodes within one fine spacing of the state's part of the entry line, of
its sure and of its possible mass. Where that part of the entry line reaches (within a fine spacing)
an obstacle or another side of ``D_q``, the robot's exit probabilities there tend to those of an
immediate exit, which the lattice does not resolve; that limit (failure, or the landing key at the
foot point on the side) is included as one more sample. Successors whose largest probability is
below :data:`PRUNE` are merged into ``U``, which keeps the model small and is sound for both bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely

from scipy.sparse import csc_matrix, identity

from .chain import LATTICE_VECTORS, direction_table, fitted_rates, lattice_subset, to_lattice
from .montecarlo import edge_frames
from .sparse_lu import solve_many

__all__ = [
    "DELTA", "FACTOR", "FIRST", "RATIO", "PRUNE", "WINDOW", "START_RADIUS", "MIN_START_RADIUS", "domain_planes", "domain_corners", "edge_breaks",
    "segment_of", "TriangleGeometry", "FineLattice", "fine_lattice", "landing_columns", "landing_keys", "Landing",
    "landing_solve", "entry_samples", "edge_coordinates", "start_samples", "entry_limits", "point_limits", "interval_samples",
    "state_intervals",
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
#: Half-width, in fine spacings, of the window along a side around a lattice arm's exit point.
WINDOW = 1.0
#: Radius, in lattice spacings ``h``, around the start point of the fine nodes behind the start state's
#: intervals (refinement shrinks it down to :data:`MIN_START_RADIUS`: 1.5 fine spacings).
START_RADIUS = 1.5
MIN_START_RADIUS = START_RADIUS / FACTOR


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
    domain planes (normals (3, 2), offsets (3,)) or None; ``planes`` the triangle's own domain planes;
    ``walls`` the part of the free-space boundary near the domain (a shapely geometry).
    """

    corners: np.ndarray
    interior: np.ndarray
    breaks: tuple[np.ndarray, np.ndarray, np.ndarray]
    first_state: np.ndarray
    neighbour_planes: tuple
    planes: tuple[np.ndarray, np.ndarray]
    walls: object
    corner: float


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
        inside = (pts[sel] @ normal.T - offset).min(axis=1) > geom.corner
        a, b = c[k], c[(k + 1) % 3]
        length = float(np.hypot(*(b - a)))
        t = (pts[sel] - a) @ (b - a) / length
        seg = segment_of(t, geom.breaks[k])
        count = len(geom.breaks[k]) + 1
        out[sel[inside]] = geom.first_state[k] + (count - 1 - seg[inside])
    return out


def landing_keys(geom: TriangleGeometry, free: object, side: np.ndarray, points: np.ndarray, failure: int,
                 unresolved: int, width: float) -> np.ndarray:
    """(m, 3) landing keys of exits through ``side`` (m,) at ``points`` (m, 2): the distinct successor
    states (:func:`landing_columns`) at the point and ``width`` to either side of it along the side,
    in decreasing order, padded with -1."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    c = geom.corners
    along = np.roll(c, -1, axis=0) - c
    along /= np.hypot(along[:, 0], along[:, 1])[:, None]
    shift = width * along[side]
    cols = np.sort(np.stack([landing_columns(geom, free, side, pts + f * shift, failure, unresolved)
                             for f in (-1.0, 0.0, 1.0)], axis=1), axis=1)
    keys = np.stack([cols[:, 0], np.where(cols[:, 1] != cols[:, 0], cols[:, 1], -1),
                     np.where(cols[:, 2] != cols[:, 1], cols[:, 2], -1)], axis=1)
    return -np.sort(-keys, axis=1)


def _membership(keys: np.ndarray, successors: np.ndarray) -> np.ndarray:
    """(K, C) whether successor ``c`` belongs to key ``k``."""
    return (keys[:, :, None] == successors[None, None, :]).any(axis=1)


@dataclass(frozen=True, eq=False)
class Landing:
    """The landing distribution of one (triangle, action): at the fine nodes ``points`` (m, 2), the
    probability ``mass`` (m, K) of each landing key ``keys`` (K, 3) (see :func:`landing_keys`)."""

    points: np.ndarray
    keys: np.ndarray
    mass: np.ndarray

    @cached_property
    def columns(self) -> np.ndarray:
        """(C,) the successor states of the keys, increasing."""
        return np.unique(self.keys[self.keys >= 0])

    @cached_property
    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        member = _membership(self.keys, self.columns)
        return member.astype(float), (member & (member.sum(axis=1) == 1)[:, None]).astype(float)

    def possible(self, rows: np.ndarray) -> np.ndarray:
        """(r, C) at the nodes ``rows``: per successor the mass of the keys it belongs to."""
        return self.mass[rows] @ self._tables[0]

    def sure(self, rows: np.ndarray) -> np.ndarray:
        """(r, C) at the nodes ``rows``: per successor the mass of its own single-state key."""
        return self.mass[rows] @ self._tables[1]

    @cached_property
    def probs(self) -> np.ndarray:
        """(m, C) a point estimate of each successor's probability: a key's mass split equally among
        its states."""
        member = _membership(self.keys, self.columns)
        return self.mass @ (member / member.sum(axis=1, keepdims=True))


def landing_solve(
    fine: FineLattice, geom: TriangleGeometry, free: object, policy: np.ndarray, *, directions: int, sigma: float,
    umax: float, failure: int, unresolved: int,
) -> Landing:
    """The landing distribution of every fine node under the direction indices ``policy`` (m,): one
    sparse LU factorisation, one right-hand side per landing key."""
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
    keys = np.full((len(d), 3), -1, dtype=np.int64)
    keys[:, 0] = failure
    keys[at_side] = landing_keys(geom, free, d[at_side] - m, fine.ends[li[at_side], column[li[at_side], lj[at_side]]],
                                 failure, unresolved, WINDOW * fine.h)
    distinct, which = np.unique(keys, axis=0, return_inverse=True)
    rhs = np.zeros((m, len(distinct)))
    np.add.at(rhs, (li, which.reshape(-1)), prob[li, lj])
    r, c = np.nonzero(dest < m)
    system = identity(m, format="csc") - csc_matrix((prob[r, c], (r, dest[r, c])), shape=(m, m))
    mass = solve_many(system, rhs)
    total = mass.sum(axis=1)
    if np.any(np.abs(total - 1.0) > 1e-9):
        raise ArithmeticError(f"a landing distribution sums to {float(total[np.argmax(np.abs(total - 1))])!r}, not 1")
    return Landing(points=fine.points, keys=distinct, mass=mass)


def entry_samples(chain: Landing, corners: np.ndarray, edge: int, lo: float, hi: float, delta: float,
                  hf: float, coordinates: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Indices of the fine nodes within one fine spacing of the entry line of ``edge`` (``delta``
    inside it) whose position along the edge lies within ``[lo, hi]`` widened by half a spacing.
    ``coordinates``: :func:`edge_coordinates` of the chain's nodes, when already computed."""
    d, t = edge_coordinates(chain.points, corners) if coordinates is None else coordinates
    d, t = d[:, edge], t[:, edge]
    pick = (np.abs(d - delta) <= hf) & (t >= lo - 0.5 * hf) & (t <= hi + 0.5 * hf)
    return np.flatnonzero(pick)


def edge_coordinates(points: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3) signed distances of ``points`` to each edge of ``corners`` (inward positive) and (m, 3) their
    positions along each edge from its first end."""
    normal, offset = edge_frames(corners)
    d = np.stack([points @ normal[k] - offset[k] for k in range(3)], axis=1)
    t = np.empty_like(d)
    for k in range(3):
        a, b = corners[k], corners[(k + 1) % 3]
        t[:, k] = (points - a) @ (b - a) / float(np.hypot(*(b - a)))
    return d, t


def start_samples(chain: Landing, point: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the landing chain's nodes within ``radius`` of ``point`` (at least the nearest one)."""
    gap = np.hypot(*(chain.points - np.asarray(point, dtype=float)).T)
    near = np.flatnonzero(gap <= radius)
    return near if len(near) else np.array([int(np.argmin(gap))])


def entry_limits(geom: TriangleGeometry, free: object, edge: int, lo: float, hi: float, delta: float, hf: float,
                 failure: int, unresolved: int) -> np.ndarray:
    """(L, 3) landing keys of the immediate exits that the part of the entry line of ``edge`` between
    positions ``lo`` and ``hi`` along it reaches within ``hf``: failure where it comes that close to an
    obstacle, the key at the foot point on each other side of the domain it comes that close to."""
    c = geom.corners
    a, b = c[edge], c[(edge + 1) % 3]
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    inward = np.array([-u[1], u[0]])
    origin = a + delta * inward
    normal_r, offset_r = geom.neighbour_planes[edge]
    side = normal_r @ inward > -1.0 + 1e-9  # all but the neighbour's side on this edge
    normal = np.concatenate([geom.planes[0], normal_r[side]])
    offset = np.concatenate([geom.planes[1] + geom.corner, offset_r[side]])
    slope, base = normal @ u, normal @ origin - offset
    flat = np.abs(slope) < 1e-12
    if np.any(flat & (base <= 0.0)):
        return np.zeros((0, 3), dtype=np.int64)
    with np.errstate(divide="ignore"):
        cut = -base / slope
    t0 = max(lo, -2.0 * length, float(np.max(cut[~flat & (slope > 0)], initial=-np.inf)))
    t1 = min(hi, 3.0 * length, float(np.min(cut[~flat & (slope < 0)], initial=np.inf)))
    if t1 <= t0:
        return np.zeros((0, 3), dtype=np.int64)
    ends = origin + np.array([t0, t1])[:, None] * u
    out = [[failure, -1, -1]] if shapely.distance(shapely.LineString(ends), geom.walls) < hf else []
    for x in ends:
        out.extend(point_limits(geom, free, x, hf, failure, unresolved, skip=edge, walls=False).tolist())
    return _unique_rows(np.array(out, dtype=np.int64).reshape(-1, 3))


def point_limits(geom: TriangleGeometry, free: object, point: np.ndarray, hf: float, failure: int,
                 unresolved: int, *, skip: int = -1, walls: bool = True) -> np.ndarray:
    """(L, 3) landing keys of the immediate exits near ``point`` (within ``hf``): failure next to an
    obstacle (checked if ``walls``), the key at the foot point on each side of the domain (but
    ``skip``) that close."""
    x = np.asarray(point, dtype=float).reshape(2)
    out = [[failure, -1, -1]] if walls and shapely.distance(shapely.Point(x), geom.walls) < hf else []
    normal, offset = geom.planes
    gap = normal @ x - offset
    for k in np.flatnonzero(gap < hf):
        if k == skip:
            continue
        if not geom.interior[k]:
            out.append([failure, -1, -1])
            continue
        foot = x - gap[k] * normal[k]
        out.extend(landing_keys(geom, free, np.array([k]), foot[None], failure, unresolved, WINDOW * hf).tolist())
    return np.array(out, dtype=np.int64).reshape(-1, 3)


def interval_samples(landing: Landing, rows: np.ndarray, limits: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(successors (C,), possible (r, C), sure (r, C)) of the samples behind one state's intervals:
    the fine nodes ``rows`` of ``landing`` and one immediate exit per landing key of ``limits`` (L, 3)."""
    succ, possible, sure = landing.columns, landing.possible(rows), landing.sure(rows)
    if not len(limits):
        return succ, possible, sure
    every = np.union1d(succ, limits[limits >= 0])
    if len(every) > len(succ):
        at = np.searchsorted(every, succ)
        wide = np.zeros((len(rows), len(every)))
        wide[:, at] = possible
        possible, wide = wide, np.zeros((len(rows), len(every)))
        wide[:, at] = sure
        sure, succ = wide, every
    member = _membership(limits, succ)
    return succ, np.vstack([possible, member]), np.vstack([sure, member & (member.sum(axis=1) == 1)[:, None]])


def state_intervals(successors: np.ndarray, possible: np.ndarray, sure: np.ndarray, unresolved: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(successors, lo, hi) over samples (rows) of each successor's ``possible`` and ``sure`` mass: the
    min of the sure and the max of the possible mass; successors whose largest possible mass is below
    :data:`PRUNE` merged into ``unresolved`` (their masses summed)."""
    succ, possible, sure = successors, np.clip(possible, 0.0, 1.0), np.clip(sure, 0.0, 1.0)
    top = possible.max(axis=0)
    small = (top < PRUNE) | (succ == unresolved)
    lo, hi = sure.min(axis=0), np.minimum(top, 1.0)
    if small.any():
        keep = ~small
        at = int(np.searchsorted(succ[keep], unresolved))
        merged_hi = float(np.minimum(possible[:, small].sum(axis=1), 1.0).max())
        merged_lo = float(sure[:, small].sum(axis=1).min())
        succ, lo, hi = (_placed(x[keep], at, y) for x, y in ((succ, unresolved), (lo, merged_lo), (hi, merged_hi)))
    keep = hi > 0.0
    return succ[keep], lo[keep], hi[keep]


def _placed(x: np.ndarray, at: int, value: float) -> np.ndarray:
    """``x`` with ``value`` inserted before position ``at`` (``np.insert`` costs tens of microseconds)."""
    return np.concatenate([x[:at], np.array([value], dtype=x.dtype), x[at:]])


def _unique_rows(a: np.ndarray) -> np.ndarray:
    """The distinct rows of the integer array ``a`` (n, k) in lexicographic order: ``np.unique(a, axis=0)``
    without its cost on a few rows."""
    if len(a) < 2:
        return a
    a = a[np.lexsort(a.T[::-1])]
    keep = np.ones(len(a), dtype=bool)
    keep[1:] = np.any(a[1:] != a[:-1], axis=1)
    return a[keep]
