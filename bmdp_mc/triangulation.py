"""A labelled constrained Delaunay triangulation of a workspace's free space, and point location.

Obstacles are holes and region boundaries are constraint segments, so every triangle lies in the free
space and wholly inside one region or outside all of them (:func:`triangulate`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry import LineString, MultiLineString

from .errors import WorkspaceError
from .workspace import Workspace

__all__ = ["Triangulation", "triangulate", "DEFAULT_TRIANGLES", "DEFAULT_MIN_ANGLE", "STEINER_LIMIT"]

#: Target triangle count when neither the caller nor the workspace asks for one (the paper's count).
DEFAULT_TRIANGLES = 826
#: Vertices the quality mesh may add (at least 20 per requested triangle) before the map is called too narrow.
STEINER_LIMIT = 100_000
#: Minimum angle in degrees of the quality mesh (Triangle terminates reliably up to about 33).
DEFAULT_MIN_ANGLE = 30.0


@dataclass(frozen=True, eq=False)
class Triangulation:
    """A triangle mesh with counter-clockwise ``triangles`` and per-triangle region labels.

    ``neighbors[t, k]`` is the triangle across edge k of triangle t, the edge joining vertices
    ``triangles[t, k]`` and ``triangles[t, (k + 1) % 3]``; it is -1 when that edge lies on the
    boundary of the free space. ``region[t]`` indexes ``region_names`` (-1: in no region).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    neighbors: np.ndarray
    region: np.ndarray
    region_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.triangles)
        shapes = {
            "vertices": (self.vertices, np.float64, (-1, 2)),
            "triangles": (self.triangles, np.int64, (n, 3)),
            "neighbors": (self.neighbors, np.int64, (n, 3)),
            "region": (self.region, np.int64, (n,)),
        }
        for name, (array, dtype, shape) in shapes.items():
            a = np.array(array, dtype=dtype)
            if a.ndim != len(shape) or any(s not in (-1, d) for s, d in zip(shape, a.shape)):
                raise ValueError(f"Triangulation.{name} has shape {a.shape}, expected {shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "region_names", tuple(self.region_names))

    @cached_property
    def back_edges(self) -> np.ndarray:
        """(n, 3) ``back_edges[t, k]``: the edge of the neighbour ``neighbors[t, k]`` that leads back to ``t``
        (-1 where edge k lies on the boundary)."""
        nb = self.neighbors
        back = np.argmax(nb[np.maximum(nb, 0)] == np.arange(len(nb))[:, None, None], axis=2)
        out = np.where(nb >= 0, back, -1)
        out.setflags(write=False)
        return out

    @classmethod
    def from_mesh(
        cls, vertices: np.ndarray, triangles: np.ndarray, region: np.ndarray, region_names: tuple[str, ...] = ()
    ) -> Triangulation:
        """Build from vertices, triangles and labels, orienting triangles counter-clockwise and
        deriving the neighbours from shared edges."""
        vertices = np.asarray(vertices, dtype=np.float64)
        tris = np.array(triangles, dtype=np.int64)
        p = vertices[tris]
        cw = _cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]) < 0
        tris[cw] = tris[cw][:, ::-1]
        return cls(vertices, tris, _neighbors(tris), np.asarray(region, dtype=np.int64), tuple(region_names))

    @property
    def num_triangles(self) -> int:
        """Number of triangles."""
        return len(self.triangles)

    @cached_property
    def points(self) -> np.ndarray:
        """Corner coordinates, shape (n, 3, 2)."""
        return self.vertices[self.triangles]

    @cached_property
    def areas(self) -> np.ndarray:
        """Triangle areas, shape (n,)."""
        p = self.points
        return 0.5 * _cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])

    @cached_property
    def centroids(self) -> np.ndarray:
        """Triangle centroids, shape (n, 2)."""
        return self.points.mean(axis=1)

    def locate(self, points: np.ndarray) -> np.ndarray:
        """Index of the triangle containing each of the (m, 2) points, -1 outside the free space.

        A point on an edge shared by two triangles goes to one of them.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return self._grid.locate(pts)

    @cached_property
    def _grid(self) -> _Grid:
        return _Grid(self.points)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _neighbors(tris: np.ndarray) -> np.ndarray:
    """Triangle across each edge (k, k+1) of every triangle, -1 where no other triangle shares it."""
    n = len(tris)
    a = tris.reshape(-1)
    b = np.roll(tris, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (int(tris.max(initial=0)) + 1) + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = ks[1:] == ks[:-1]
    if np.any(same[1:] & same[:-1]):
        raise ValueError("an edge is shared by more than two triangles")
    out = np.full(3 * n, -1, dtype=np.int64)
    first, second = order[:-1][same], order[1:][same]
    out[first] = second // 3
    out[second] = first // 3
    return out.reshape(n, 3)


class _Grid:
    """Uniform bucket grid over the triangles' bounding boxes for vectorised point location."""

    def __init__(self, points: np.ndarray) -> None:
        n = len(points)
        self.points = points
        self.lo = points.reshape(-1, 2).min(axis=0) if n else np.zeros(2)
        hi = points.reshape(-1, 2).max(axis=0) if n else np.ones(2)
        extent = np.maximum(hi - self.lo, 1e-300)
        self.hi = hi
        cells = max(1, 2 * n)
        aspect = extent[0] / extent[1]
        nx = max(1, int(round(math.sqrt(cells * aspect))))
        ny = max(1, int(round(cells / nx)))
        self.shape = np.array([nx, ny])
        self.size = extent / self.shape
        self.tol = 1e-12 * float(extent.max())
        tmin = self._cell(points.min(axis=1))
        tmax = self._cell(points.max(axis=1))
        counts = (tmax[:, 0] - tmin[:, 0] + 1) * (tmax[:, 1] - tmin[:, 1] + 1)
        tri = np.repeat(np.arange(n), counts)
        offset = np.arange(len(tri)) - np.repeat(np.cumsum(counts) - counts, counts)
        width = np.repeat(tmax[:, 0] - tmin[:, 0] + 1, counts)
        cx = np.repeat(tmin[:, 0], counts) + offset % width
        cy = np.repeat(tmin[:, 1], counts) + offset // width
        cell = cy * nx + cx
        area = np.abs(_cross(points[:, 1] - points[:, 0], points[:, 2] - points[:, 0]))
        order = np.lexsort((-area[tri], cell))  # by cell, the larger triangles first (likelier hits)
        self.candidates = tri[order]
        self.start = np.searchsorted(cell[order], np.arange(nx * ny + 1))
        self.edges = np.roll(points, -1, axis=1) - points  # edge k from corner k to corner k+1
        self.edge_len = np.hypot(self.edges[..., 0], self.edges[..., 1])

    def _cell(self, xy: np.ndarray) -> np.ndarray:
        c = np.floor((xy - self.lo) / self.size).astype(np.int64)
        return np.clip(c, 0, self.shape - 1)

    def locate(self, pts: np.ndarray) -> np.ndarray:
        out = np.full(len(pts), -1, dtype=np.int64)
        inside = np.all((pts >= self.lo - self.tol) & (pts <= self.hi + self.tol), axis=1)
        pending = np.flatnonzero(inside)
        c = self._cell(pts[pending])
        cell = c[:, 1] * self.shape[0] + c[:, 0]
        slot, end = self.start[cell], self.start[cell + 1]
        while len(pending):  # test each pending point against the next candidate of its cell
            keep = slot < end
            pending, slot, end = pending[keep], slot[keep], end[keep]
            t = self.candidates[slot]
            rel = pts[pending, None, :] - self.points[t]
            ok = np.all(_cross(self.edges[t], rel) >= -self.tol * self.edge_len[t], axis=1)
            out[pending[ok]] = t[ok]
            pending, slot, end = pending[~ok], slot[~ok] + 1, end[~ok]
        return out


def triangulate(
    ws: Workspace,
    *,
    triangles: int | None = None,
    min_angle: float = DEFAULT_MIN_ANGLE,
    max_area: float | None = None,
) -> Triangulation:
    """Constrained quality Delaunay triangulation of ``ws.free`` labelled by the regions of ``ws``.

    Parameters
    ----------
    ws
        The workspace.
    triangles
        Target triangle count: the area bound is chosen (deterministically) to come closest to it.
        Defaults to ``ws.triangles``, else :data:`DEFAULT_TRIANGLES`. Not with ``max_area``.
    min_angle
        Minimum angle in degrees (Triangle's ``q`` switch), between 0 and 34.
    max_area
        Maximum triangle area (Triangle's ``a`` switch) instead of a target count.

    Raises
    ------
    WorkspaceError
        When a gap or sliver of the map is so narrow that the quality mesh would need more than
        ``max(STEINER_LIMIT, 20 * triangles)`` added vertices.
    """
    import triangle as tr

    if triangles is not None and max_area is not None:
        raise ValueError("give either triangles or max_area, not both")
    if not 0 <= min_angle <= 34:
        raise ValueError(f"min_angle must lie in [0, 34] degrees, got {min_angle}")
    if max_area is not None and not max_area > 0:
        raise ValueError(f"max_area must be positive, got {max_area}")
    target = triangles if triangles is not None else ws.triangles or DEFAULT_TRIANGLES
    if target < 1:
        raise ValueError(f"triangles must be positive, got {target}")
    pslg = _pslg(ws)
    quality = f"pq{min_angle:.12g}AQ" if min_angle > 0 else "pAQ"

    def run(area: float) -> dict:
        return tr.triangulate(pslg, f"{quality}a{area:.17g}")

    limit = max(STEINER_LIMIT, 20 * target)
    coarse = tr.triangulate(pslg, f"{quality}S{limit}")
    if len(coarse["vertices"]) - len(pslg["vertices"]) >= limit:
        p = coarse["vertices"][coarse["triangles"]]
        x, y = p[np.argmin(np.abs(_cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])))].mean(axis=0)
        raise WorkspaceError(
            f"{ws.name}: no mesh with minimum angle {min_angle:g} degrees has fewer than {limit} added vertices;"
            f" the map has a very narrow gap or sliver near ({x:.6g}, {y:.6g}): widen it or lower the minimum angle"
        )
    mesh = run(max_area) if max_area is not None else _fit_count(run, coarse, target, ws.free.area)
    attributes = mesh.get("triangle_attributes", np.zeros(len(mesh["triangles"])))
    region = np.asarray(attributes).reshape(-1).round().astype(np.int64) - 1
    return Triangulation.from_mesh(mesh["vertices"], mesh["triangles"], region, tuple(ws.region_names))


def _fit_count(run, coarse: dict, target: int, free_area: float, steps: int = 40) -> dict:
    """The mesh closest to ``target`` triangles over a bisection on log(max_area); ``coarse`` has no area bound."""
    if len(coarse["triangles"]) >= target:
        return coarse
    lo, hi = math.log(free_area / target / 64), math.log(free_area)  # bounds of log(max_area)
    best, best_gap = coarse, abs(len(coarse["triangles"]) - target)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        mesh = run(math.exp(mid))
        n = len(mesh["triangles"])
        if abs(n - target) < best_gap:
            best, best_gap = mesh, abs(n - target)
        if n == target or hi - lo < 1e-9:
            break
        if n > target:
            lo = mid
        else:
            hi = mid
    return best


def _pslg(ws: Workspace) -> dict[str, np.ndarray]:
    """Vertices, segments, hole points and region seeds for Triangle."""
    lines = [LineString(ring.coords) for poly in _polygons(ws.free) for ring in (poly.exterior, *poly.interiors)]
    lines += [LineString(p.exterior.coords) for p in ws.regions.values()]
    noded = shapely.union_all(lines)
    parts = noded.geoms if isinstance(noded, MultiLineString) else [noded]
    index: dict[tuple[float, float], int] = {}
    segments = set()
    for line in parts:
        ids = [index.setdefault((float(x), float(y)), len(index)) for x, y in line.coords]
        segments.update((min(a, b), max(a, b)) for a, b in zip(ids[:-1], ids[1:]) if a != b)
    outside = ws.bounds.convex_hull.difference(ws.free)
    holes = [np.asarray(p.representative_point().coords[0]) for p in _polygons(outside)]
    seeds = [(*p.representative_point().coords[0], i + 1, 0.0) for i, p in enumerate(ws.regions.values())]
    pslg = {
        "vertices": np.array(list(index), dtype=np.float64),
        "segments": np.array(sorted(segments), dtype=np.int32),
    }
    if holes:
        pslg["holes"] = np.array(holes, dtype=np.float64)
    if seeds:
        pslg["regions"] = np.array(seeds, dtype=np.float64)
    return pslg


def _polygons(geom) -> list:
    if geom.is_empty:
        return []
    return list(geom.geoms) if hasattr(geom, "geoms") else [geom]
