"""Workspaces: a 2-D map with obstacles, named proposition regions, a start point and a robot model.

A workspace is read from JSON (see :func:`load_workspace`)::

    {
      "name": "corridor",
      "bounds": [0, 0, 10, 2],
      "obstacles": [[[4, 0], [6, 0], [5, 1]]],
      "regions": {"goal": {"rect": [8, 0.5, 9, 1.5]}},
      "start": [1, 1],
      "robot": {"sigma": 0.1, "umax": 1.0},
      "triangles": 300
    }

A polygon is a list of at least three ``[x, y]`` vertices (closing vertex optional), or an axis-aligned
rectangle written ``[x0, y0, x1, y1]`` or ``{"rect": [x0, y0, x1, y1]}``. Obstacles are removed from
the bounds (they may touch each other and the bounds); regions must lie inside the bounds, may touch
obstacles and each other but not overlap them, and their names must be usable as LTL atoms. Only
``bounds``, ``start`` are required; ``triangles`` is the default size of the discretisation.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.validation import explain_validity

from .errors import WorkspaceError
from .ltl.ast import KEYWORDS as LTL_KEYWORDS  # words reserved by the co-safe LTL syntax
from .textfile import read_text

__all__ = ["Robot", "Workspace", "load_workspace", "parse_workspace", "LTL_KEYWORDS", "FORMAT_KEYS"]

#: Keys a workspace JSON object may have.
FORMAT_KEYS: tuple[str, ...] = ("name", "bounds", "obstacles", "regions", "start", "robot", "triangles")
_ROBOT_KEYS = ("sigma", "umax")
_ATOM = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Robot:
    """A single integrator ``dx = u dt + sigma dW`` with ``|u| <= umax``."""

    sigma: float = 0.1
    umax: float = 1.0

    def __post_init__(self) -> None:
        for key in _ROBOT_KEYS:
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool)) or not (
                math.isfinite(value) and value > 0
            ):
                raise WorkspaceError(f"robot.{key} must be a positive finite number, got {value!r}")


@dataclass(frozen=True, eq=False)
class Workspace:
    """A validated map: ``free`` is the bounds minus the obstacles.

    ``regions`` keeps file order; a region's index in :attr:`region_names` is its label in
    :class:`~bmdp_mc.triangulation.Triangulation`. ``free`` is a Polygon, or a MultiPolygon when the
    obstacles cut the free space into several parts. Construction checks the geometry (raising
    :class:`WorkspaceError`) and normalises the polygons; equality and hashing follow :meth:`digest`.
    """

    bounds: Polygon
    obstacles: tuple[Polygon, ...] = ()
    regions: dict[str, Polygon] = field(default_factory=dict)
    start: tuple[float, float] = (0.0, 0.0)
    robot: Robot = Robot()
    name: str = "workspace"
    triangles: int | None = None
    free: Polygon | MultiPolygon = field(init=False, repr=False)

    def __post_init__(self) -> None:
        problems: list[str] = []
        polygons = {"bounds": self.bounds, **{f"obstacle {i}": p for i, p in enumerate(self.obstacles)},
                    **{f"region {n!r}": p for n, p in self.regions.items()}}
        for what, poly in polygons.items():
            if not isinstance(poly, Polygon) or poly.is_empty or poly.interiors or not poly.is_valid:
                problems.append(f"{what}: not a valid simple shapely Polygon")
        problems += _name_problems(self.regions)
        if not problems:
            _check_geometry(self.bounds, list(self.obstacles), dict(self.regions), self.start, problems)
        if problems:
            raise WorkspaceError("\n".join(f"{self.name}: {p}" for p in problems))
        normalised = {
            "bounds": shapely.normalize(self.bounds),
            "obstacles": tuple(shapely.normalize(p) for p in self.obstacles),
            "regions": {n: shapely.normalize(p) for n, p in self.regions.items()},
            "start": (float(self.start[0]), float(self.start[1])),
            "free": shapely.normalize(_free(self.bounds, self.obstacles)),
        }
        for key, value in normalised.items():
            object.__setattr__(self, key, value)  # frozen dataclass

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Workspace) and self.digest() == other.digest()

    def __hash__(self) -> int:
        return hash(self.digest())

    @property
    def region_names(self) -> list[str]:
        """Region names in file order."""
        return list(self.regions)

    def region_of(self, points: np.ndarray) -> np.ndarray:
        """Index into :attr:`region_names` of the region covering each of the (m, 2) points, or -1."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        out = np.full(len(pts), -1, dtype=np.int64)
        for i, poly in enumerate(self.regions.values()):
            out[(out == -1) & shapely.intersects_xy(poly, pts[:, 0], pts[:, 1])] = i
        return out

    def in_free(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask of the (m, 2) points in the interior of the free space."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        return shapely.contains_xy(self.free, pts[:, 0], pts[:, 1])

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (vertex lists), which :meth:`from_dict` reads back to an equal workspace."""
        d: dict[str, Any] = {
            "name": self.name,
            "bounds": _vertices(self.bounds),
            "obstacles": [_vertices(p) for p in self.obstacles],
            "regions": {k: _vertices(p) for k, p in self.regions.items()},
            "start": [float(self.start[0]), float(self.start[1])],
            "robot": {"sigma": float(self.robot.sigma), "umax": float(self.robot.umax)},
        }
        if self.triangles is not None:
            d["triangles"] = self.triangles
        return d

    @classmethod
    def from_dict(cls, d: Any, *, source: str = "workspace") -> Workspace:
        """Build and validate a workspace from its JSON form; ``source`` prefixes error lines."""
        return parse_workspace(d, source=source)

    def digest(self) -> str:
        """A SHA-256 hex digest of the canonical content (geometry, region order, start, robot, names,
        triangles); equal for every spelling of the same map."""
        canonical = self.to_dict()
        canonical["regions"] = list(canonical["regions"].items())  # region order fixes the labels
        text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _vertices(poly: Polygon) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in poly.exterior.coords[:-1]]


def load_workspace(path: str | Path) -> Workspace:
    """Read and validate a workspace JSON file.

    Raises
    ------
    WorkspaceError
        One line per problem found, each prefixed with the file name.
    """
    path = Path(path)
    text = read_text(path, error=WorkspaceError, kind="a workspace JSON file")
    try:
        data = json.loads(text, object_pairs_hook=_JSONObject)
    except json.JSONDecodeError as exc:
        raise WorkspaceError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:
        raise WorkspaceError(f"{path}: not a workspace: JSON nested too deeply") from None
    return parse_workspace(data, source=str(path), default_name=path.stem)


class _JSONObject(dict):
    """A JSON object that remembers the keys it saw more than once (json keeps only the last value)."""

    def __init__(self, pairs: list[tuple[str, Any]]) -> None:
        super().__init__(pairs)
        counts = Counter(key for key, _ in pairs)
        self.duplicates = sorted(key for key, n in counts.items() if n > 1)


def _duplicates(obj: dict) -> list[str]:
    return getattr(obj, "duplicates", [])


def parse_workspace(data: Any, *, source: str = "workspace", default_name: str = "workspace") -> Workspace:
    """Validate the JSON value ``data`` and build the workspace; all problems go into one WorkspaceError."""
    problems: list[str] = []
    if not isinstance(data, dict):
        raise WorkspaceError(f"{source}: a workspace must be a JSON object, got {_kind(data)}")
    problems += [f"duplicate key {key!r}" for key in _duplicates(data)]
    for key in data:
        if key not in FORMAT_KEYS:
            problems.append(f"unknown key {key!r} (expected one of {', '.join(FORMAT_KEYS)})")
    for key in ("bounds", "start"):
        if key not in data:
            problems.append(f"missing key {key!r}")

    name = data.get("name", default_name)
    if not isinstance(name, str):
        problems.append(f"name must be a string, got {_kind(name)}")
        name = default_name

    bounds = _polygon(data["bounds"], "bounds", problems) if "bounds" in data else None

    obstacles_raw = data.get("obstacles", [])
    obstacles: list[Polygon | None] = []
    if not isinstance(obstacles_raw, list):
        problems.append(f"obstacles must be a list of polygons, got {_kind(obstacles_raw)}")
    else:
        obstacles = [_polygon(p, f"obstacle {i}", problems) for i, p in enumerate(obstacles_raw)]

    regions_raw = data.get("regions", {})
    regions: dict[str, Polygon | None] = {}
    if not isinstance(regions_raw, dict):
        problems.append(f"regions must be an object mapping names to polygons, got {_kind(regions_raw)}")
    else:
        problems += [f"duplicate region name {rname!r}" for rname in _duplicates(regions_raw)]
        problems += _name_problems(regions_raw)
        for rname, p in regions_raw.items():
            regions[rname] = _polygon(p, f"region {rname!r}", problems)

    start = _point(data["start"], problems) if "start" in data else None
    robot = _robot(data.get("robot", {}), problems)
    triangles = data.get("triangles")
    if triangles is not None and (not isinstance(triangles, int) or isinstance(triangles, bool) or triangles < 2):
        problems.append(f"triangles must be an integer >= 2, got {triangles!r}")
        triangles = None

    if bounds is not None:
        _check_geometry(bounds, obstacles, regions, start, problems)
    if problems:
        raise WorkspaceError("\n".join(f"{source}: {p}" for p in problems))
    assert bounds is not None and start is not None and robot is not None
    return Workspace(
        bounds=bounds,
        obstacles=tuple(obstacles),  # type: ignore[arg-type]
        regions=dict(regions),  # type: ignore[arg-type]
        start=start,
        robot=robot,
        name=name,
        triangles=triangles,
    )


def _name_problems(regions: dict) -> list[str]:
    problems = []
    for name in regions:
        if not (isinstance(name, str) and _ATOM.match(name)):
            problems.append(f"region name {name!r} is not an identifier [A-Za-z_][A-Za-z0-9_]*")
        elif name in LTL_KEYWORDS:
            problems.append(f"region name {name!r} is an LTL keyword")
    return problems


def _free(bounds: Polygon, obstacles) -> Polygon | MultiPolygon:
    return bounds.difference(shapely.union_all(list(obstacles))) if len(obstacles) else bounds


def _check_geometry(
    bounds: Polygon,
    obstacles: list[Polygon | None],
    regions: dict[str, Polygon | None],
    start: tuple[float, float] | None,
    problems: list[str],
) -> None:
    good_obstacles = [(i, p) for i, p in enumerate(obstacles) if p is not None]
    good_regions = [(n, p) for n, p in regions.items() if p is not None]
    for i, p in good_obstacles:
        if not bounds.covers(p):
            problems.append(f"obstacle {i} is not inside the bounds")
    for n, p in good_regions:
        if not bounds.covers(p):
            problems.append(f"region {n!r} is not inside the bounds")
        for i, q in good_obstacles:
            if _interiors_meet(p, q):
                problems.append(f"region {n!r} overlaps obstacle {i} (common area {p.intersection(q).area:.3g})")
    for a, (n, p) in enumerate(good_regions):
        for m, q in good_regions[a + 1 :]:
            if _interiors_meet(p, q):
                problems.append(f"regions {n!r} and {m!r} overlap (common area {p.intersection(q).area:.3g})")
    if start is not None and all(p is not None for p in obstacles):
        free = _free(bounds, [p for _, p in good_obstacles])
        if free.is_empty:
            problems.append("the obstacles cover the whole bounds: no free space")
        elif not free.contains(Point(start)):
            problems.append(f"start point ({start[0]:g}, {start[1]:g}) is not in the free space")


def _interiors_meet(a: Polygon, b: Polygon) -> bool:
    return bool(a.relate_pattern(b, "T********"))


def _kind(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), "a number" if isinstance(value, (int, float)) else type(value).__name__
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _polygon(spec: Any, what: str, problems: list[str]) -> Polygon | None:
    """Parse a polygon spec; on failure append one problem line and return None."""
    if isinstance(spec, dict):
        if set(spec) != {"rect"}:
            problems.append(f"{what}: a polygon object must have exactly the key 'rect', got {sorted(spec)}")
            return None
        spec = spec["rect"]
        if not (isinstance(spec, list) and len(spec) == 4):
            problems.append(f"{what}: 'rect' must be [x0, y0, x1, y1]")
            return None
    if not isinstance(spec, list):
        problems.append(f"{what}: a polygon must be a list of [x, y] vertices or [x0, y0, x1, y1], got {_kind(spec)}")
        return None
    if len(spec) == 4 and all(not isinstance(v, list) for v in spec):
        if not all(_is_number(v) for v in spec):
            problems.append(f"{what}: rectangle coordinates must be finite numbers")
            return None
        x0, y0, x1, y1 = (float(v) for v in spec)
        if not (x0 < x1 and y0 < y1):
            problems.append(f"{what}: rectangle [x0, y0, x1, y1] needs x0 < x1 and y0 < y1")
            return None
        return shapely.normalize(Polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))
    vertices: list[tuple[float, float]] = []
    for k, v in enumerate(spec):
        if not (isinstance(v, list) and len(v) == 2 and all(_is_number(c) for c in v)):
            problems.append(f"{what}: vertex {k} must be [x, y] with finite numbers, got {json.dumps(v)}")
            return None
        vertices.append((float(v[0]), float(v[1])))
    if len(vertices) > 1 and vertices[0] == vertices[-1]:
        vertices.pop()
    if len(set(vertices)) < 3:
        problems.append(f"{what}: a polygon needs at least 3 distinct vertices, got {len(set(vertices))}")
        return None
    if shapely.MultiPoint(vertices).convex_hull.area <= 0:
        problems.append(f"{what}: the vertices are collinear, the polygon has no area")
        return None
    poly = Polygon(vertices)
    if not poly.is_valid:
        problems.append(f"{what}: invalid polygon: {_validity_reason(poly)}")
        return None
    return shapely.normalize(poly)


def _validity_reason(poly: Polygon) -> str:
    """GEOS's reason, e.g. ``Self-intersection[2 1]``, as ``self-intersection at (2, 1)``."""
    reason = explain_validity(poly)
    m = re.fullmatch(r"(.*?)\s*\[(\S+) (\S+)\]", reason)
    return f"{m[1].lower()} at ({float(m[2]):g}, {float(m[3]):g})" if m else reason.lower()


def _point(spec: Any, problems: list[str]) -> tuple[float, float] | None:
    if isinstance(spec, list) and len(spec) == 2 and all(_is_number(c) for c in spec):
        return float(spec[0]), float(spec[1])
    problems.append(f"start must be [x, y] with finite numbers, got {json.dumps(spec)}")
    return None


def _robot(spec: Any, problems: list[str]) -> Robot | None:
    if not isinstance(spec, dict):
        problems.append(f"robot must be an object with keys sigma, umax, got {_kind(spec)}")
        return None
    problems += [f"robot: duplicate key {key!r}" for key in _duplicates(spec)]
    for key in spec:
        if key not in _ROBOT_KEYS:
            problems.append(f"robot: unknown key {key!r} (expected sigma, umax)")
    values = {}
    for key in _ROBOT_KEYS:
        if key in spec:
            v = spec[key]
            if not _is_number(v) or v <= 0:
                problems.append(f"robot.{key} must be a positive number, got {json.dumps(v)}")
                continue
            values[key] = float(v)
    return Robot(**values)
