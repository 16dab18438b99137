"""Labelled constrained Delaunay triangulation and point location, checked against shapely and brute force."""

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
import shapely
from shapely.geometry import Point

from bmdp_mc.triangulation import Triangulation, triangulate
from bmdp_mc.errors import WorkspaceError
from bmdp_mc.workspace import load_workspace, parse_workspace

MODELS = Path(__file__).resolve().parent.parent / "models"
MAPS = ["warehouse.json", "workspaces/corridor.json", "workspaces/enclosed.json", "workspaces/mixed.json"]


@pytest.fixture(scope="module", params=MAPS)
def case(request):
    ws = load_workspace(MODELS / request.param)
    return ws, triangulate(ws)


@pytest.fixture(scope="module")
def warehouse():
    ws = load_workspace(MODELS / "warehouse.json")
    return ws, triangulate(ws)


def tri_polygons(tri: Triangulation) -> np.ndarray:
    return shapely.polygons(np.concatenate([tri.points, tri.points[:, :1]], axis=1))


def brute_force_containing(tri: Triangulation, pts: np.ndarray, margin: float) -> np.ndarray:
    """(m, n) mask of point m being at least ``margin`` inside triangle n (barycentric coordinates)."""
    a, b, c = (tri.points[:, k][None] for k in range(3))
    p = pts[:, None, :]
    det = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1])
    l1 = ((p[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1])) / det
    l2 = ((b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (p[..., 0] - a[..., 0]) * (b[..., 1] - a[..., 1])) / det
    return (l1 >= margin) & (l2 >= margin) & (1 - l1 - l2 >= margin)


def test_counter_clockwise_and_areas_sum_to_free_area(case):
    ws, tri = case
    assert np.all(tri.areas > 0)
    assert tri.areas.sum() == pytest.approx(ws.free.area, rel=1e-9)
    union = shapely.union_all(tri_polygons(tri))
    assert union.symmetric_difference(ws.free).area <= 1e-9 * ws.free.area


def test_back_edges_lead_back_across_the_same_edge(case):
    """``back_edges[t, k]`` is the edge of the neighbour across edge k that has t across it, and joins the
    same two vertices; -1 exactly on the boundary."""
    _, tri = case
    t, k = np.nonzero(tri.neighbors >= 0)
    r, j = tri.neighbors[t, k], tri.back_edges[t, k]
    assert np.array_equal(tri.neighbors[r, j], t)
    mine = np.sort(np.stack([tri.triangles[t, k], tri.triangles[t, (k + 1) % 3]], axis=1), axis=1)
    theirs = np.sort(np.stack([tri.triangles[r, j], tri.triangles[r, (j + 1) % 3]], axis=1), axis=1)
    assert np.array_equal(mine, theirs)
    assert np.array_equal(tri.back_edges < 0, tri.neighbors < 0)


def test_no_triangle_overlaps_an_obstacle(case):
    ws, tri = case
    polys = tri_polygons(tri)
    for obstacle in ws.obstacles:
        assert np.all(shapely.area(shapely.intersection(polys, obstacle)) <= 1e-12 * tri.areas)
    outside = ws.bounds.convex_hull.difference(ws.bounds)
    assert np.all(shapely.area(shapely.intersection(polys, outside)) <= 1e-12 * tri.areas)


def test_labels_match_centroids_and_no_triangle_straddles_a_region(case):
    ws, tri = case
    assert tri.region_names == tuple(ws.region_names)
    np.testing.assert_array_equal(tri.region, ws.region_of(tri.centroids))
    polys = tri_polygons(tri)
    for i, region in enumerate(ws.regions.values()):
        inside = shapely.area(shapely.intersection(polys, region))
        labelled = tri.region == i
        np.testing.assert_allclose(inside[labelled], tri.areas[labelled], rtol=1e-9)
        assert np.all(inside[~labelled] <= 1e-12 * tri.areas[~labelled])
        assert tri.areas[labelled].sum() == pytest.approx(region.area, rel=1e-9)


def test_every_region_has_triangles(case):
    ws, tri = case
    assert set(np.unique(tri.region)) >= set(range(len(ws.regions)))


def test_adjacency_symmetric_and_matches_shared_edges(case):
    _, tri = case
    edges = defaultdict(list)  # independent oracle: edge -> [(triangle, k)]
    for t, (a, b, c) in enumerate(tri.triangles.tolist()):
        for k, (u, v) in enumerate(((a, b), (b, c), (c, a))):
            edges[frozenset((u, v))].append((t, k))
    assert all(len(v) <= 2 for v in edges.values())
    for owners in edges.values():
        if len(owners) == 1:
            (t, k), = owners
            assert tri.neighbors[t, k] == -1
        else:
            (t, k), (u, j) = owners
            assert tri.neighbors[t, k] == u and tri.neighbors[u, j] == t
            # counter-clockwise neighbours traverse the shared edge in opposite directions
            assert tri.triangles[t, k] == tri.triangles[u, (j + 1) % 3]
            assert tri.triangles[t, (k + 1) % 3] == tri.triangles[u, j]


def test_boundary_edges_are_exactly_the_free_space_boundary(case):
    ws, tri = case
    p = tri.points
    q = np.roll(p, -1, axis=1)
    mid = 0.5 * (p + q)
    on_boundary = tri.neighbors == -1
    dist = shapely.distance(ws.free.boundary, shapely.points(mid[on_boundary]))
    assert np.all(dist <= 1e-9)
    assert np.all(shapely.contains_xy(ws.free, *mid[~on_boundary].T))
    lengths = np.hypot(*(q - p)[on_boundary].T)
    assert lengths.sum() == pytest.approx(ws.free.boundary.length, rel=1e-9)


def test_locate_agrees_with_brute_force(case):
    ws, tri = case
    x0, y0, x1, y1 = ws.bounds.bounds
    rng = np.random.default_rng(5)
    pts = rng.uniform([x0 - 1, y0 - 1], [x1 + 1, y1 + 1], size=(4000, 2))
    found = tri.locate(pts)
    strict = brute_force_containing(tri, pts, 1e-9)
    loose = brute_force_containing(tri, pts, -1e-9)
    assert np.all(strict.sum(axis=1) <= 1)
    has_strict = strict.any(axis=1)
    np.testing.assert_array_equal(found[has_strict], strict[has_strict].argmax(axis=1))
    hit = found >= 0
    assert np.all(loose[np.flatnonzero(hit), found[hit]])  # any hit does contain the point
    np.testing.assert_array_equal(hit, ws.in_free(pts))  # oracle: shapely, independent of the mesh
    assert np.any(~hit) and np.any(hit)


def test_locate_on_vertices_and_shared_edges_is_never_minus_one(case):
    ws, tri = case
    p = tri.points
    mid = 0.5 * (p + np.roll(p, -1, axis=1))
    interior_mid = mid[tri.neighbors >= 0]
    found = tri.locate(interior_mid)
    assert np.all(found >= 0)
    t, k = np.nonzero(tri.neighbors >= 0)
    assert np.all((found == t) | (found == tri.neighbors[t, k]))
    inner_vertices = tri.vertices[shapely.contains_xy(ws.free, *tri.vertices.T)]
    assert np.all(tri.locate(inner_vertices) >= 0)


def test_locate_is_minus_one_in_obstacles_and_outside():
    ws = load_workspace(MODELS / "warehouse.json")
    tri = triangulate(ws)
    rng = np.random.default_rng(1)
    in_obstacles = np.concatenate(
        [rng.uniform(o.bounds[:2], o.bounds[2:], size=(200, 2)) for o in ws.obstacles]
    )
    outside = np.concatenate([rng.uniform(-5, 0, (100, 2)), rng.uniform(20, 25, (100, 2)), [[np.nan, 1.0]]])
    assert np.all(tri.locate(in_obstacles) == -1)
    assert np.all(tri.locate(outside) == -1)
    assert tri.locate(np.empty((0, 2))).shape == (0,)
    assert tri.region[tri.locate(np.array([[5.5, 4.5], [18.0, 10.0]]))].tolist() == [0, 8]


def test_warehouse_count_and_quality(warehouse):
    ws, tri = warehouse
    assert abs(tri.num_triangles - 826) <= 0.05 * 826
    p = tri.points
    sides = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=2)  # side k opposite corner k + 2
    a, b, c = sides.T
    cos = np.clip((a**2 + c**2 - b**2) / (2 * a * c), -1, 1)  # angle at corner 1, between sides 0 and 1
    angles = [np.degrees(np.arccos(cos))]
    angles.append(np.degrees(np.arccos(np.clip((a**2 + b**2 - c**2) / (2 * a * b), -1, 1))))
    angles.append(180 - angles[0] - angles[1])
    assert np.min(angles) >= 30 - 1e-6  # the warehouse has only right-angled input corners
    assert ws.digest() == load_workspace(MODELS / "warehouse.json").digest()


@pytest.mark.parametrize("target", [300, 900, 2500])
def test_requested_count_is_hit_closely(target):
    ws = load_workspace(MODELS / "workspaces/mixed.json")
    tri = triangulate(ws, triangles=target)
    assert abs(tri.num_triangles - target) <= 0.03 * target


def test_count_below_the_quality_mesh_gives_the_quality_mesh():
    ws = load_workspace(MODELS / "workspaces/mixed.json")
    coarsest = triangulate(ws, max_area=10 * ws.free.area)
    assert coarsest.num_triangles > 20
    assert triangulate(ws, triangles=20).num_triangles == coarsest.num_triangles


def test_max_area_bounds_every_triangle_and_is_deterministic():
    ws = load_workspace(MODELS / "workspaces/corridor.json")
    a = triangulate(ws, max_area=0.05)
    b = triangulate(ws, max_area=0.05)
    assert a.areas.max() <= 0.05
    for name in ("vertices", "triangles", "neighbors", "region"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert triangulate(ws, max_area=0.02).num_triangles > a.num_triangles
    with pytest.raises(ValueError):
        triangulate(ws, triangles=10, max_area=0.1)


def test_from_mesh_rebuilds_neighbours_and_orientation(warehouse):
    _, tri = warehouse
    clockwise = tri.triangles[:, ::-1]
    again = Triangulation.from_mesh(tri.vertices, clockwise, tri.region, tri.region_names)
    np.testing.assert_array_equal(again.triangles, tri.triangles)
    np.testing.assert_array_equal(again.neighbors, tri.neighbors)
    assert not tri.triangles.flags.writeable


def test_enclosed_region_lies_in_its_own_component():
    ws = load_workspace(MODELS / "workspaces/enclosed.json")
    tri = triangulate(ws)
    assert ws.free.geom_type == "MultiPolygon"
    vault = ws.region_names.index("vault")
    # flood fill over the adjacency from the start triangle never reaches the vault
    start = int(tri.locate(np.array([ws.start]))[0])
    seen, stack = {start}, [start]
    while stack:
        for u in tri.neighbors[stack.pop()]:
            if u >= 0 and u not in seen:
                seen.add(int(u))
                stack.append(int(u))
    reached = tri.region[sorted(seen)]
    assert vault not in reached and ws.region_names.index("dock") in reached
    inner = [p for p in ws.free.geoms if p.contains(Point(5, 5))][0]
    assert tri.num_triangles - len(seen) == np.sum(shapely.contains_xy(inner, *tri.centroids.T))


def test_too_narrow_gap_is_a_clear_error():
    ws = parse_workspace({"bounds": [0, 0, 10, 10], "start": [1, 1], "obstacles": [[2, 2, 4, 4], [4 + 1e-7, 2, 6, 4]]})
    with pytest.raises(WorkspaceError, match="very narrow gap or sliver near") as info:
        triangulate(ws)
    x, y = map(float, str(info.value).split("near (")[1].split(")")[0].split(", "))
    assert x == pytest.approx(4, abs=1e-3) and 2 <= y <= 4  # in the gap between the two obstacles
    coarse = triangulate(ws, min_angle=0, triangles=10)  # without the angle bound it meshes
    assert coarse.areas.sum() == pytest.approx(ws.free.area, rel=1e-9) and coarse.num_triangles < 100


@st.composite
def random_maps(draw):
    """A 10 x 10 map cut into a 4 x 4 grid of cells; each cell holds an obstacle, a region or nothing,
    as a random rectangle or right triangle inside the cell (so nothing overlaps; shapes may touch)."""
    kinds = draw(st.lists(st.sampled_from(["free", "obstacle", "region"]), min_size=16, max_size=16))
    kinds[0] = "free"  # the start cell
    coord = st.integers(0, 10).map(lambda k: k / 10)  # snapped: shapes touch exactly or keep apart
    obstacles, regions = [], {}
    for cell, kind in enumerate(kinds):
        if kind == "free":
            continue
        x, y = 2.5 * (cell % 4), 2.5 * (cell // 4)
        u = sorted(draw(st.lists(coord, min_size=2, max_size=2, unique=True)))
        v = sorted(draw(st.lists(coord, min_size=2, max_size=2, unique=True)))
        rect = [x + 2.5 * u[0], y + 2.5 * v[0], x + 2.5 * u[1], y + 2.5 * v[1]]
        shape = rect if draw(st.booleans()) else [[rect[0], rect[1]], [rect[2], rect[1]], [rect[0], rect[3]]]
        if kind == "obstacle":
            obstacles.append(shape)
        else:
            regions[f"r{cell}"] = shape
    return parse_workspace({"bounds": [0, 0, 10, 10], "obstacles": obstacles, "regions": regions,
                            "start": [1.25, 1.25]})


@settings(max_examples=15, deadline=None)
@given(ws=random_maps(), seed=st.integers(0, 2**16))
def test_random_maps_keep_every_invariant(ws, seed):
    tri = triangulate(ws, triangles=300, min_angle=25)
    assert np.all(tri.areas > 0) and tri.areas.sum() == pytest.approx(ws.free.area, rel=1e-9)
    np.testing.assert_array_equal(tri.region, ws.region_of(tri.centroids))
    polys = tri_polygons(tri)
    for i, region in enumerate(ws.regions.values()):
        assert tri.areas[tri.region == i].sum() == pytest.approx(region.area, rel=1e-9)
    for obstacle in ws.obstacles:
        assert np.all(shapely.area(shapely.intersection(polys, obstacle)) <= 1e-12 * tri.areas)
    rebuilt = Triangulation.from_mesh(tri.vertices, tri.triangles, tri.region)
    np.testing.assert_array_equal(rebuilt.neighbors, tri.neighbors)
    pts = np.random.default_rng(seed).uniform(-0.5, 10.5, size=(1000, 2))
    found = tri.locate(pts)
    np.testing.assert_array_equal(found >= 0, ws.in_free(pts))
    hit = found >= 0
    assert np.all(brute_force_containing(tri, pts[hit], -1e-9)[np.arange(hit.sum()), found[hit]])
