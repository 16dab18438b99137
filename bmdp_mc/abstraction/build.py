"""Building an :class:`~bmdp_mc.abstraction.model.Abstraction`: triangulate, number the entry states,
then compute the local controllers and landing intervals of fixed batches of triangles, in parallel
processes, and assemble the interval MDP (:mod:`.entry` describes the construction).

The batches do not depend on the number of processes, so the result is bitwise the same for any
``jobs``, and on a Dask cluster (``client``) for any number of workers.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import shapely

from ..errors import BmdpError
from ..numerics import one_blas_thread
from ..parallel import parallel_map
from ..progress import progress_bar
from ..triangulation import Triangulation, triangulate
from ..workspace import Workspace, load_workspace
from .chain import DIRECTION_COUNTS, nearest_in_table, node_table, triangle_chain
from .controllers import TIME_WEIGHT, solve_batch
from .entry import (
    DELTA, FACTOR, FIRST, PRUNE, RATIO, START_RADIUS, WINDOW, Landing, TriangleGeometry, domain_corners,
    domain_planes, edge_breaks, edge_coordinates, entry_limits, entry_samples, fine_lattice, interval_samples,
    landing_solve, point_limits, start_samples, state_intervals,
)
from .intervals import FAILURE_LABEL, UNRESOLVED_LABEL, Rows, assemble_imdp
from .model import Abstraction, EntryStates

__all__ = [
    "build", "AbstractionError", "DEFAULT_DENSITY", "DEFAULT_DIRECTIONS", "BATCH", "CONSTRUCTION", "ORIGIN",
    "entry_states", "triangle_geometry", "triangle_intervals", "landing_chain",
]

#: Chain nodes per unit area (the paper's sampling density).
DEFAULT_DENSITY = 750.0
#: Control directions at full speed.
DEFAULT_DIRECTIONS = 8
#: Lattice origin in units of h: generic, so that no vertex with simple coordinates is a lattice
#: point and no lattice arm ends exactly on a triangle corner.
ORIGIN = (0.3183098861837907, 0.5772156649015329)
#: Version of the construction (stored in ``options``; bumped when the same options give other
#: intervals): 1 node extremes, 2 extremes beyond a margin, 3 entry states with the switching rule, 4 entry
#: states with landing windows and immediate-exit limits.
CONSTRUCTION = 4
#: Triangles per batch (one block-diagonal solve); fixed so results do not depend on ``jobs``.
BATCH = 24


class AbstractionError(BmdpError, ValueError):
    """Build options that cannot give an abstraction (the message names the culprit)."""


def entry_states(tri: Triangulation, h: float,
                 breaks: Callable[[int, int, float], np.ndarray] | None = None) -> EntryStates:
    """Number the entry states: per triangle, per edge with a free neighbour (local order), per segment.
    ``breaks(q, k, length)`` gives the segment boundaries of edge ``k`` of ``q`` (default: graded,
    :func:`~.entry.edge_breaks`; both triangles of an edge must get mirrored boundaries)."""
    n = tri.num_triangles
    pts = tri.points
    rows = []
    first = np.full((n, 3), -1, dtype=np.int64)
    for q in range(n):
        for k in range(3):
            if tri.neighbors[q, k] < 0:
                continue
            a, b = pts[q, k], pts[q, (k + 1) % 3]
            length = float(np.hypot(*(b - a)))
            breaks_k = edge_breaks(length, h) if breaks is None else breaks(q, k, length)
            bounds = np.concatenate([[-np.inf], breaks_k, [np.inf]])
            first[q, k] = len(rows)
            rows += [(q, k, s, bounds[s], bounds[s + 1]) for s in range(len(breaks_k) + 1)]
    arr = np.array(rows, dtype=float).reshape(-1, 5)
    return EntryStates(
        triangle=arr[:, 0].astype(np.int64), edge=arr[:, 1].astype(np.int64), segment=arr[:, 2].astype(np.int64),
        span=arr[:, 3:5].copy(), first=first,
    )


def triangle_geometry(tri: Triangulation, states: EntryStates, q: int, delta: float, h: float,
                      free: object) -> TriangleGeometry:
    """The :class:`~.entry.TriangleGeometry` of triangle ``q`` in the free space ``free``."""
    pts, nb = tri.points, tri.neighbors
    corners = pts[q]
    breaks, first, planes = [], np.full(3, -1, dtype=np.int64), []
    for k in range(3):
        r = int(nb[q, k])
        if r < 0:
            breaks.append(np.zeros(0))
            planes.append(None)
            continue
        breaks.append(states.breaks(q, k))
        first[k] = states.first[r, tri.back_edges[q, k]]
        planes.append(domain_planes(pts[r], nb[r] >= 0, delta))
    interior = nb[q] >= 0
    dom = domain_corners(corners, interior, delta)
    near = shapely.box(*(dom.min(axis=0) - 2 * h), *(dom.max(axis=0) + 2 * h))
    return TriangleGeometry(corners=corners, interior=interior, breaks=tuple(breaks), first_state=first,
                            neighbour_planes=tuple(planes), planes=domain_planes(corners, interior, delta),
                            walls=shapely.intersection(free.boundary, near), corner=delta)


def _solve_triangles(
    geoms: list[TriangleGeometry], states: list[list[tuple[int, float, float]]], free: object, h: float,
    sigma: float, umax: float, directions: int, delta: float, failure: int, unresolved: int,
    start: tuple[int, np.ndarray] | None, first: int,
) -> tuple[list, list, list, Rows | None]:
    """Worker: per triangle of a batch (``first`` numbers them) its coarse nodes, per action the
    nodes' control directions, the intervals of its entry states' choices (``states[t]``: (edge, lo, hi)),
    packed (:class:`~.intervals.Rows`), and those of the start state when ``start = (t, point)`` is in it."""
    origin = np.array(ORIGIN) * h
    domains = [domain_corners(g.corners, g.interior, delta) for g in geoms]
    chains = [triangle_chain(d, h=h, sigma=sigma, umax=umax, directions=directions, origin=tuple(origin))
              for d in domains]
    for i, chain in enumerate(chains):
        if chain.size == 0:
            raise AbstractionError(
                f"triangle {first + i} holds no chain node at lattice spacing h = {h:.4g}; "
                "raise the density or use fewer triangles"
            )
    targets = [[k for k in range(3) if g.interior[k]] for g in geoms]
    results = iter(solve_batch(domains, chains, targets, time_cost=TIME_WEIGHT * umax / h,
                               diffusion=0.5 * sigma * sigma, umax=umax))
    nodes, policies, intervals, start_rows = [], [], [], None
    for t, (g, dom, chain, edges) in enumerate(zip(geoms, domains, chains, targets)):
        done = [next(results)[0].astype(np.int8) for _ in edges]
        nodes.append(chain.nodes)
        policies.append(done)
        if not edges:
            intervals.append(Rows.pack([]))
            continue
        here = (start[1], START_RADIUS) if start is not None and start[0] == t else None
        rows, first_rows = triangle_intervals(g, chain.nodes, done, states[t], free, here, h=h, sigma=sigma, umax=umax,
                                              directions=directions, delta=delta, failure=failure,
                                              unresolved=unresolved)
        intervals.append(rows)
        start_rows = first_rows if first_rows is not None else start_rows
    return nodes, policies, intervals, start_rows


def triangle_intervals(geom: TriangleGeometry, nodes: np.ndarray, policies: list[np.ndarray],
                       states: list[tuple[int, float, float]], free: object, start: tuple[np.ndarray, float] | None,
                       *, h: float, sigma: float, umax: float, directions: int, delta: float, failure: int,
                       unresolved: int) -> tuple[Rows, Rows | None]:
    """The intervals of one triangle from its controllers (direction indices ``policies`` at its coarse
    ``nodes``): the :func:`entry_rows` of its entry states (``states``: (edge, lo, hi)), one after the
    other, and with ``start`` = (point, radius) the :func:`point_rows` of a start state there (else None)."""
    dom = domain_corners(geom.corners, geom.interior, delta)
    solved = landings(dom, nodes, geom, policies, free, h=h, sigma=sigma, umax=umax, directions=directions,
                      failure=failure, unresolved=unresolved)
    coordinates = edge_coordinates(solved[0].points, geom.corners) if solved else None
    rows = Rows.pack(row for e, lo, hi in states
                     for row in entry_rows(solved, geom, free, e, lo, hi, delta, h / FACTOR, failure, unresolved,
                                           coordinates))
    first = None if start is None else Rows.pack(point_rows(solved, geom, free, start[0], h, failure, unresolved,
                                                            start[1]))
    return rows, first


def entry_rows(solved: list[Landing], geom: TriangleGeometry, free: object, edge: int, lo: float, hi: float,
               delta: float, hf: float, failure: int, unresolved: int,
               coordinates: tuple[np.ndarray, np.ndarray] | None = None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per landing of ``solved`` (one per action), the (successors, lo, hi) of the entry state of ``edge``
    between positions ``lo`` and ``hi`` along it (``coordinates``: as for :func:`~.entry.entry_samples`)."""
    rows = _nonempty(entry_samples(solved[0], geom.corners, edge, lo, hi, delta, hf, coordinates), solved[0],
                     geom.corners, edge, lo, hi, delta)
    limits = entry_limits(geom, free, edge, lo, hi, delta, hf, failure, unresolved)
    return [state_intervals(*interval_samples(x, rows, limits), unresolved) for x in solved]


def point_rows(solved: list[Landing], geom: TriangleGeometry, free: object, point: np.ndarray, h: float,
               failure: int, unresolved: int, radius: float = START_RADIUS
               ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per landing of ``solved``, the (successors, lo, hi) of a start state at ``point``: the fine
    nodes within ``radius`` h and the immediate exits within a fine spacing."""
    near = start_samples(solved[0], point, radius * h)
    limits = point_limits(geom, free, point, h / FACTOR, failure, unresolved)
    return [state_intervals(*interval_samples(x, near, limits), unresolved) for x in solved]


def landings(domain: np.ndarray, nodes: np.ndarray, geom: TriangleGeometry, policies: list[np.ndarray], free: object,
             *, h: float, sigma: float, umax: float, directions: int, failure: int, unresolved: int) -> list[Landing]:
    """The :class:`~.entry.Landing` of each of a triangle's controllers (direction indices at its coarse ``nodes``)."""
    frame = {"h": h, "origin": np.array(ORIGIN) * h}
    fine = fine_lattice(domain, free, directions=directions, **frame)
    lookup = nearest_in_table(node_table(nodes, domain, **frame), fine.points, **frame)
    return [landing_solve(fine, geom, free, p[lookup].astype(np.int64), directions=directions, sigma=sigma,
                          umax=umax, failure=failure, unresolved=unresolved) for p in policies]


def landing_chain(abstraction: Abstraction, q: int, action: int) -> Landing:
    """The :class:`~.entry.Landing` of (``q``, ``action``) of a built abstraction, recomputed as in the build."""
    A = abstraction
    h, delta = float(A.options["h"]), A.delta
    sigma, umax = float(A.workspace.robot.sigma), float(A.workspace.robot.umax)
    geom = A.geometry(q)
    dom = domain_corners(geom.corners, geom.interior, delta)
    with one_blas_thread():
        return landings(dom, A.chain_nodes(q), geom, [A.node_policy(q, action)], A.workspace.free, h=h, sigma=sigma,
                        umax=umax, directions=int(A.options["directions"]), failure=A.failure,
                        unresolved=A.unresolved)[0]


def _nonempty(rows: np.ndarray, fine: Landing, corners: np.ndarray, edge: int, lo: float, hi: float, delta: float) -> np.ndarray:
    """``rows``, or (for a segment no fine node lies near) the two fine nodes nearest to the middle
    of the segment's part of the entry line within the triangle."""
    if len(rows):
        return rows
    a, b = corners[edge], corners[(edge + 1) % 3]
    length = float(np.hypot(*(b - a)))
    mid = 0.5 * (max(lo, 0.0) + min(hi, length))
    normal = np.array([-(b - a)[1], (b - a)[0]]) / length
    point = a + (b - a) * (mid / length) + delta * normal
    return np.argsort(np.hypot(*(fine.points - point).T))[:2]


def _solve_star(args: tuple) -> tuple:
    """The task of one batch: :func:`_solve_triangles` with BLAS on one thread (:mod:`bmdp_mc.numerics`)."""
    with one_blas_thread():
        return _solve_triangles(*args)


def build(
    workspace: Workspace | str | Path,
    *,
    density: float = DEFAULT_DENSITY,
    triangles: int | None = None,
    directions: int = DEFAULT_DIRECTIONS,
    jobs: int | None = None,
    progress: bool | Callable[[int, int], None] = False,
    client: Any = None,
) -> Abstraction:
    """Build the BMDP abstraction of a workspace (a :class:`Workspace` or the path of its JSON file).

    ``density`` is chain nodes per unit area (lattice spacing ``h = density ** -0.5``), ``triangles``
    the target triangle count (default: the workspace's), ``directions`` the number of full-speed
    controls (8 or 16), ``jobs`` the number of processes (default: all cores). ``client`` (a
    ``distributed.Client``, instead of ``jobs``) runs the batches as tasks of its Dask cluster. ``progress``
    is a callable ``(done, total)`` called after each batch of triangles (True: a bar on stderr).
    """
    started = time.perf_counter()
    ws = workspace if isinstance(workspace, Workspace) else load_workspace(workspace)
    if not (isinstance(density, (int, float)) and math.isfinite(density) and density > 0):
        raise AbstractionError(f"density must be a positive number, got {density!r}")
    if directions not in DIRECTION_COUNTS:
        raise AbstractionError(f"directions must be one of {DIRECTION_COUNTS}, got {directions!r}")
    if client is not None and jobs is not None:
        raise AbstractionError("give jobs (local processes) or client (a Dask cluster), not both")
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise AbstractionError(f"jobs must be at least 1, got {jobs}")
    report = progress_bar("abstract", unit=f"tasks of {BATCH} triangles") if progress is True else (progress or None)
    for name in (FAILURE_LABEL, UNRESOLVED_LABEL):
        if name in ws.regions:
            raise AbstractionError(f"region name {name!r} is reserved; rename the region")

    tri = triangulate(ws, triangles=triangles)
    n = tri.num_triangles
    h = 1.0 / math.sqrt(float(density))
    delta = DELTA * h
    sigma, umax = float(ws.robot.sigma), float(ws.robot.umax)
    states = entry_states(tri, h)
    count = len(states.triangle)
    failure, unresolved = count + 1, count + 2
    q0 = int(tri.locate(np.array([ws.start]))[0])
    if q0 < 0:
        raise AbstractionError(f"the start point {ws.start} lies in no triangle")
    geoms = [triangle_geometry(tri, states, q, delta, h, ws.free) for q in range(n)]
    per_triangle = [[] for _ in range(n)]
    for s in range(count):
        per_triangle[states.triangle[s]].append((int(states.edge[s]), float(states.span[s, 0]), float(states.span[s, 1])))
    free = ws.free
    tasks = [
        (geoms[s: s + BATCH], per_triangle[s: s + BATCH], free, h, sigma, umax, directions, delta, failure,
         unresolved, (q0 - s, np.asarray(ws.start, dtype=float)) if s <= q0 < s + BATCH else None, s)
        for s in range(0, n, BATCH)
    ]
    outputs = parallel_map(_solve_star, tasks, jobs=jobs, report=report, client=client)
    nodes = [x for out in outputs for x in out[0]]
    policies = [x for out in outputs for x in out[1]]
    intervals = [x for out in outputs for x in out[2]]
    start_rows = next(out[3] for out in outputs if out[3] is not None)
    del outputs  # the intervals' blocks are held by ``intervals`` alone: assembling gives each back once copied

    targets = [[k for k in range(3) if tri.neighbors[q, k] >= 0] for q in range(n)]
    imdp = assemble_imdp(tri, targets, states, intervals, start_rows, q0)
    choice_edge = np.concatenate([np.array(t if t else [-1], dtype=np.int64) for t in targets])
    sizes = []
    for q in range(n):
        sizes += [len(nodes[q])] * len(targets[q]) if targets[q] else [0]
    counts = np.array([len(x) for x in nodes])
    rows = [x for per in policies for x in per]
    abstraction = Abstraction(
        imdp=imdp,
        triangulation=tri,
        workspace=ws,
        options={
            "construction": CONSTRUCTION,
            "density": float(density),
            "h": h,
            "origin": [ORIGIN[0] * h, ORIGIN[1] * h],
            "triangles": n,
            "directions": int(directions),
            "delta": DELTA,
            "factor": FACTOR,
            "first": FIRST,
            "ratio": RATIO,
            "prune": PRUNE,
            "window": WINDOW,
            "start_radius": START_RADIUS,
            "time_weight": TIME_WEIGHT,
            "batch": BATCH,
        },
        seconds=0.0,
        states=states,
        start_triangle=q0,
        node_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        nodes=np.concatenate(nodes),
        choice_edge=choice_edge,
        choice_node_offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        policy=np.concatenate(rows) if rows else np.zeros(0, dtype=np.int8),
    )
    object.__setattr__(abstraction, "seconds", time.perf_counter() - started)
    return abstraction
