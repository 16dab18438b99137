"""The locally consistent Markov chain of ``dx = u dt + sigma dW`` on one triangle.

Nodes are the points of a square lattice of spacing ``h`` (``1/h^2`` = density, nodes per unit area)
strictly inside the triangle. The control set is the disc ``|u| <= umax``, represented by
``directions`` (8 or 16) full-speed controls, each along a lattice vector ``e``: the axis vectors
(1, 0), (0, 1), ..., the diagonals (1, 1), ... and, for 16, the knight vectors (2, 1), (1, 2), ...

Under the control along ``e`` a node jumps along the four arms ``+e, -e, +f, -f`` with ``f = e``
turned by 90 degrees (``|f| = |e|``), so the generator splits into two 1-D operators:
``umax d/de + D d2/de2`` along the drift and ``D d2/df2`` across it (``D = sigma^2 / 2``). Each 1-D
operator gets rates that are exact for 1-D exit problems:

* along the drift, exponentially fitted (Scharfetter-Gummel) rates: they annihilate ``1`` and
  ``exp(-umax x / D)``, the solutions of ``D f'' + umax f' = 0``, and match the drift exactly;
  on a regular arm ``a = b = L`` they are ``(D/L^2) B(-umax L/D)`` forward and
  ``(D/L^2) B(umax L/D)`` backward, ``B(z) = z / (e^z - 1)``;
* across it, the zero-drift (Shortley-Weller) rates ``2D / (b (a + b))`` and ``2D / (a (a + b))``.

Because the transverse arm is perpendicular to the drift there is no numerical cross-diffusion
(an axis-split upwind or fitted scheme for a diagonal drift adds ``~h |u|`` of diffusion across the
drift). An arm that would leave the triangle is shortened to end exactly on the boundary; its end is
an exit through the edge it crosses (the first one along the arm; the lowest edge index on a tie at a
vertex). The chain is locally consistent (Definition 4.1): the mean jump is ``u dt`` exactly and the
covariance is ``sigma^2 I dt + O(h) dt``.

All geometry is computed in lattice coordinates (units of ``h`` from the lattice ``origin``);
:func:`lattice_region` handles any convex region given
by half-planes (the refined chain of :mod:`.refine` uses a triangle cut by a window).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = [
    "LATTICE_VECTORS", "DIRECTION_COUNTS", "TriangleChain", "triangle_chain", "direction_vectors", "bernoulli",
    "lattice_region", "lattice_subset", "fitted_rates", "direction_table", "to_lattice", "from_lattice",
    "node_table", "nearest_in_table",
]

#: Lattice vectors sorted by angle: axis, diagonal and knight moves (integer lattice units).
LATTICE_VECTORS: np.ndarray = np.array(
    sorted(
        [(1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1),
         (2, 1), (1, 2), (-1, 2), (-2, 1), (-2, -1), (-1, -2), (1, -2), (2, -1)],
        key=lambda v: np.arctan2(v[1], v[0]) % (2 * np.pi),
    ),
    dtype=np.int64,
)
#: Supported numbers of control directions.
DIRECTION_COUNTS: tuple[int, ...] = (8, 16)
#: Nodes closer to an edge than this (in barycentric units) are not chain states.
_NODE_EPS = 1e-9


def _vector_index(v: np.ndarray) -> int:
    return int(np.flatnonzero((LATTICE_VECTORS == v).all(axis=1))[0])


def _direction_table(count: int) -> np.ndarray:
    """(count, 4) lattice-vector indices of the arms ``+e, -e, +f, -f`` of each direction."""
    keep = [i for i, v in enumerate(LATTICE_VECTORS) if count == 16 or np.abs(v).max() == 1]
    rows = []
    for i in keep:
        e = LATTICE_VECTORS[i]
        f = np.array([-e[1], e[0]])
        rows.append([i, _vector_index(-e), _vector_index(f), _vector_index(-f)])
    return np.array(rows, dtype=np.int64)


_TABLES = {count: _direction_table(count) for count in DIRECTION_COUNTS}


def direction_table(count: int) -> np.ndarray:
    """(count, 4) indices into :data:`LATTICE_VECTORS` of the arms ``+e, -e, +f, -f`` per direction."""
    return _TABLES[count]


def direction_vectors(count: int) -> np.ndarray:
    """(count, 2) world-frame unit vectors of the control directions."""
    v = LATTICE_VECTORS[_TABLES[count][:, 0]].astype(float)
    v /= np.hypot(v[:, 0], v[:, 1])[:, None]
    return v


def bernoulli(z: np.ndarray) -> np.ndarray:
    """The Bernoulli function ``B(z) = z / (e^z - 1)``, ``B(0) = 1``, without overflow or cancellation."""
    z = np.asarray(z, dtype=float)
    small = np.abs(z) < 1e-6
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        out = z / np.expm1(z)
    return np.where(small, 1.0 - z / 2.0, out)


@dataclass(frozen=True, eq=False)
class TriangleChain:
    """The chain on one triangle for every control direction.

    ``nodes`` (N, 2) world coordinates; for each node ``i``, direction ``k`` and arm ``j``
    (``+e, -e, +f, -f``): ``dest[i, k, j]`` is a node index (< N) or ``N + edge`` for an exit
    through local edge ``edge`` (joining corners ``edge`` and ``edge + 1``), ``prob[i, k, j]`` the
    jump probability, ``hold[i, k]`` the mean holding time, ``ends[i, k, j]`` (2,) the arm's end
    point (on the edge for an exit).
    """

    nodes: np.ndarray
    dest: np.ndarray
    prob: np.ndarray
    hold: np.ndarray
    ends: np.ndarray

    @property
    def size(self) -> int:
        """Number of nodes."""
        return len(self.nodes)


def _barycentric(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lam(x) = x @ G.T + c`` for the (3, 2) counter-clockwise corners: returns (G (3, 2), c (3,))."""
    p0, p1, p2 = corners
    area2 = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0])
    g = np.empty((3, 2))
    c = np.empty(3)
    for j in range(3):
        a, b = corners[(j + 1) % 3], corners[(j + 2) % 3]
        # lam_j vanishes on the edge a-b and is 1 at corner j
        g[j] = np.array([a[1] - b[1], b[0] - a[0]]) / area2
        c[j] = (a[0] * b[1] - b[0] * a[1]) / area2
    return g, c


def lattice_region(
    planes: np.ndarray, offsets: np.ndarray, lo: np.ndarray, hi: np.ndarray, vectors: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lattice points of the box ``lo..hi`` strictly inside the convex region ``ij @ planes.T + offsets > 0``
    (lattice coordinates, one row per side) and their arms along the lattice ``vectors``.

    Returns ``nodes_ij`` (n, 2), ``target`` (n, V) (a node index, or ``n + side`` for an arm that
    leaves the region through ``side``, the first side it crosses, the lowest index on a tie) and
    ``frac`` (n, V) the arm length as a fraction of the lattice vector (1 for node to node). Nodes
    are numbered row by row along the shorter side of the box (a narrow band matrix).
    """
    return lattice_subset(planes, offsets, lo, hi, vectors)[:3]


def lattice_subset(
    planes: np.ndarray, offsets: np.ndarray, lo: np.ndarray, hi: np.ndarray, vectors: np.ndarray,
    keep: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`lattice_region` for the region's lattice points selected by ``keep`` (a function of
    the (B, 2) lattice points returning a mask; default all). An arm ending at a point of the region
    that is not selected has the target ``n + sides + k`` for the k-th such point; the fourth value
    holds their lattice coordinates (K, 2)."""
    width = hi[0] - lo[0] + 1
    height = hi[1] - lo[1] + 1
    layout = "xy" if width <= height else "ij"
    ii, jj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing=layout)
    ij = np.stack([ii.ravel(), jj.ravel()], axis=1)
    dist = ij @ planes.T + offsets
    inside = dist.min(axis=1) > _NODE_EPS
    chosen = inside if keep is None else inside & keep(ij)
    index = np.full(len(ij), -1, dtype=np.int64)
    n = int(chosen.sum())
    index[chosen] = np.arange(n)
    others = inside & ~chosen
    index[others] = n + len(planes) + np.arange(int(others.sum()))
    nodes_ij = ij[chosen]
    dist_n = dist[chosen]
    nb = nodes_ij[:, None, :] + vectors[None, :, :]  # (n, V, 2) arm ends
    ok = ((nb >= lo) & (nb <= hi)).all(axis=2)
    pos = (nb[..., 1] - lo[1]) * width + (nb[..., 0] - lo[0]) if layout == "xy" else (nb[..., 0] - lo[0]) * height + (nb[..., 1] - lo[1])
    nb_index = np.where(ok, index[np.where(ok, pos, 0)], -1)
    rate = np.stack([planes @ step for step in vectors])  # (V, sides): change of each side's distance along the arm
    with np.errstate(divide="ignore"):
        t_hit = np.where(rate < 0, dist_n[:, None, :] / np.where(rate < 0, -rate, 1.0), np.inf)  # (n, V, sides)
    side = np.argmin(t_hit, axis=2)
    exits = nb_index < 0
    target = np.where(exits, n + side, nb_index)
    frac = np.where(exits, np.minimum(np.take_along_axis(t_hit, side[..., None], axis=2)[..., 0], 1.0 + 1e-12), 1.0)
    return nodes_ij, target, frac, ij[others]


def fitted_rates(arms: np.ndarray, sigma: float, umax: float) -> np.ndarray:
    """Jump rates (..., 4) for arm lengths (..., 4) ``b, a, b', a'`` along ``+e, -e, +f, -f`` under
    the control ``umax e``: exponentially fitted along ``e``, zero-drift across it."""
    b, a, bt, at = arms[..., 0], arms[..., 1], arms[..., 2], arms[..., 3]
    d = 0.5 * sigma * sigma
    p = umax / d
    bf, bb = bernoulli(-p * b), bernoulli(p * a)
    den = bf - bb
    series = np.abs(p) * np.maximum(a, b) < 1e-5
    den = np.where(series, p * (0.5 * (a + b) + p * (b * b - a * a) / 12.0), den)
    cfit = umax / den
    return np.stack([cfit * bf / b, cfit * bb / a, 2 * d / (bt * (at + bt)), 2 * d / (at * (at + bt))], axis=-1)


def to_lattice(points: np.ndarray, *, h: float, origin: np.ndarray | tuple[float, float]) -> np.ndarray:
    """(m, 2) lattice coordinates (units of ``h``) of the (m, 2) world ``points``."""
    return (np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(origin, dtype=float)) / h


def from_lattice(ij: np.ndarray, *, h: float, origin: np.ndarray | tuple[float, float]) -> np.ndarray:
    """(m, 2) world coordinates of the (m, 2) integer lattice points ``ij``: ``origin + (i, j) h``,
    computed exactly as the chain computes its nodes (so that nodes stored as lattice indices come back
    bitwise)."""
    return np.asarray(origin, dtype=float) + np.asarray(ij).reshape(-1, 2) * h


def node_table(
    nodes: np.ndarray, corners: np.ndarray, *, h: float, origin: np.ndarray | tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The node nearest to each lattice point of the bounding box of ``corners`` (one lattice point of
    margin): ``(lo, index)`` with ``index[i - lo[0], j - lo[1]]`` the row of ``nodes`` (N, 2)."""
    from scipy.spatial import cKDTree

    ij = np.rint(to_lattice(corners, h=h, origin=origin)).astype(np.int64)
    lo, hi = ij.min(axis=0) - 1, ij.max(axis=0) + 1
    ii, jj = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    grid = np.stack([ii.ravel(), jj.ravel()], axis=1).astype(float)
    world = np.asarray(origin, dtype=float) + grid * h
    return lo, cKDTree(nodes).query(world)[1].reshape(ii.shape)


def nearest_in_table(
    table: tuple[np.ndarray, np.ndarray], points: np.ndarray, *, h: float, origin: np.ndarray | tuple[float, float],
) -> np.ndarray:
    """(m,) entry of a :func:`node_table` at the lattice point nearest to each of the (m, 2) points."""
    lo, index = table
    ij = np.rint(to_lattice(points, h=h, origin=origin)).astype(np.int64) - lo
    np.clip(ij, 0, np.array(index.shape) - 1, out=ij)
    return index[ij[:, 0], ij[:, 1]]


def triangle_chain(
    corners: np.ndarray,
    *,
    h: float,
    sigma: float,
    umax: float,
    directions: int = 8,
    origin: tuple[float, float] = (0.0, 0.0),
) -> TriangleChain:
    """The chain on the counter-clockwise triangle ``corners`` (3, 2) for lattice spacing ``h``.

    The lattice is ``origin + (i, j) h`` for integers ``i, j``.
    """
    table = _TABLES[directions]
    local = to_lattice(corners, h=h, origin=origin)
    g, c0 = _barycentric(local)
    order = [2, 0, 1]  # side k = edge k, where the barycentric coordinate of corner k + 2 vanishes
    used = np.unique(table)
    nodes_ij, target, frac = lattice_region(
        g[order], c0[order], np.floor(local.min(axis=0)).astype(np.int64),
        np.ceil(local.max(axis=0)).astype(np.int64), LATTICE_VECTORS[used],
    )
    column = np.searchsorted(used, table)  # (K, 4) columns of target / frac
    length = h * np.hypot(*LATTICE_VECTORS[table[:, 0]].T)  # (K,)
    rates = fitted_rates(frac[:, column] * length[None, :, None], sigma, umax)
    total = rates.sum(axis=-1)
    world = from_lattice(nodes_ij, h=h, origin=origin)
    arms = LATTICE_VECTORS[table] * h  # (K, 4, 2)
    return TriangleChain(
        nodes=np.ascontiguousarray(world, dtype=float).reshape(-1, 2),
        dest=np.ascontiguousarray(target[:, column]),
        prob=rates / total[..., None],
        hold=1.0 / total,
        ends=world.reshape(-1, 1, 1, 2) + frac[:, column][..., None] * arms[None],
    )
