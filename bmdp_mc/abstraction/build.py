"""Building an :class:`~bmdp_mc.abstraction.model.Abstraction`: triangulate, then compute the local
controllers of fixed batches of triangles, in parallel processes, and assemble the interval MDP.

The batches do not depend on the number of processes, so the result is bitwise the same for any
``jobs``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import BmdpError
from ..parallel import parallel_map
from ..progress import progress_bar
from ..triangulation import triangulate
from ..workspace import Workspace, load_workspace
from .boundary import FACTOR, MARGIN, WIDTH, triangle_intervals
from .chain import DIRECTION_COUNTS, triangle_chain
from .controllers import TIME_WEIGHT, solve_batch
from .intervals import FAILURE_LABEL, assemble_imdp
from .model import Abstraction

__all__ = ["build", "AbstractionError", "DEFAULT_DENSITY", "DEFAULT_DIRECTIONS", "BATCH", "CONSTRUCTION"]

#: Chain nodes per unit area (the paper's sampling density).
DEFAULT_DENSITY = 750.0
#: Control directions at full speed.
DEFAULT_DIRECTIONS = 8
#: Lattice origin in units of h: generic, so that no vertex with simple coordinates is a lattice
#: point and no lattice arm ends exactly on a triangle corner.
ORIGIN = (0.3183098861837907, 0.5772156649015329)
#: Version of the construction (stored in ``options``; bumped when the same options give other
#: intervals): 1 node extremes, 2 extremes over the states beyond the margin, with the strip.
CONSTRUCTION = 2
#: Triangles per batch (one block-diagonal solve); fixed so results do not depend on ``jobs``.
BATCH = 24


class AbstractionError(BmdpError, ValueError):
    """Build options that cannot give an abstraction (the message names the culprit)."""


def _solve_triangles(
    corners: np.ndarray, targets: list[list[int]], successors: np.ndarray, h: float, sigma: float, umax: float,
    directions: int, margin: float, first: int,
) -> tuple[list[np.ndarray], list[list[np.ndarray]], list[list[np.ndarray]], list[list[tuple]]]:
    """Worker: nodes, per-choice policies, exits and intervals for a batch of triangles (``first``
    numbers them; ``successors`` (k, 3) the successor state across each edge)."""
    origin = (ORIGIN[0] * h, ORIGIN[1] * h)
    chains = [triangle_chain(c, h=h, sigma=sigma, umax=umax, directions=directions, origin=origin) for c in corners]
    for i, chain in enumerate(chains):
        if chain.size == 0:
            raise AbstractionError(
                f"triangle {first + i} holds no chain node at lattice spacing h = {h:.4g}; "
                "raise the density or use fewer triangles"
            )
    results = iter(
        solve_batch(list(corners), chains, targets, time_cost=TIME_WEIGHT * umax / h, diffusion=0.5 * sigma * sigma, umax=umax)
    )
    policies, exits, intervals = [], [], []
    for c, chain, edges, succ in zip(corners, chains, targets, successors):
        done = [next(results) for _ in edges]
        policies.append([p.astype(np.int8) for p, _ in done])
        exits.append([x for _, x in done])
        intervals.append(
            triangle_intervals(
                c, chain.nodes, done, succ, h=h, directions=directions, sigma=sigma, umax=umax, margin=margin,
                origin=origin,
            )
            if edges
            else []
        )
    return [c.nodes for c in chains], policies, exits, intervals


def _solve_star(args: tuple) -> tuple:
    return _solve_triangles(*args)


def build(
    workspace: Workspace | str | Path,
    *,
    density: float = DEFAULT_DENSITY,
    triangles: int | None = None,
    directions: int = DEFAULT_DIRECTIONS,
    margin: float = MARGIN,
    jobs: int | None = None,
    progress: bool | Callable[[int, int], None] = False,
) -> Abstraction:
    """Build the BMDP abstraction of a workspace (a :class:`Workspace` or the path of its JSON file).

    ``density`` is chain nodes per unit area (lattice spacing ``h = density ** -0.5``), ``triangles``
    the target triangle count (default: the workspace's), ``directions`` the number of full-speed
    controls (8 or 16), ``margin`` (in lattice spacings) how far from the edges the start points lie
    whose exit probabilities the intervals bound (:mod:`.boundary`), ``jobs`` the number of processes
    (default: all cores). ``progress`` is a callable ``(done, total)`` called after each batch of
    triangles (True: a bar on stderr).
    """
    started = time.perf_counter()
    ws = workspace if isinstance(workspace, Workspace) else load_workspace(workspace)
    if not (isinstance(density, (int, float)) and math.isfinite(density) and density > 0):
        raise AbstractionError(f"density must be a positive number, got {density!r}")
    if directions not in DIRECTION_COUNTS:
        raise AbstractionError(f"directions must be one of {DIRECTION_COUNTS}, got {directions!r}")
    if not (isinstance(margin, (int, float)) and 0 <= margin < WIDTH):
        raise AbstractionError(f"margin must be a number in [0, {WIDTH:g}) lattice spacings, got {margin!r}")
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise AbstractionError(f"jobs must be at least 1, got {jobs}")
    report = progress_bar("abstract") if progress is True else (progress or None)

    if FAILURE_LABEL in ws.regions:
        raise AbstractionError(f"region name {FAILURE_LABEL!r} is reserved for the failure state; rename the region")
    tri = triangulate(ws, triangles=triangles)
    n = tri.num_triangles
    h = 1.0 / math.sqrt(float(density))
    sigma, umax = float(ws.robot.sigma), float(ws.robot.umax)
    targets = [[e for e in range(3) if tri.neighbors[q, e] >= 0] for q in range(n)]
    successors = np.where(tri.neighbors >= 0, tri.neighbors, n)
    tasks = [
        (tri.points[s: s + BATCH], targets[s: s + BATCH], successors[s: s + BATCH], h, sigma, umax, directions,
         float(margin), s)
        for s in range(0, n, BATCH)
    ]
    outputs = parallel_map(_solve_star, tasks, jobs=jobs, report=report)
    nodes = [x for out in outputs for x in out[0]]
    policies = [x for out in outputs for x in out[1]]
    exits = [x for out in outputs for x in out[2]]
    intervals = [x for out in outputs for x in out[3]]

    start = tri.locate(np.array([ws.start]))[0]
    if start < 0:
        raise AbstractionError(f"the start point {ws.start} lies in no triangle")
    imdp = assemble_imdp(tri.neighbors, targets, intervals, tri.region, tri.region_names, int(start))

    choice_edge = np.concatenate([np.array(t if t else [-1], dtype=np.int64) for t in targets] + [np.array([-1])])
    rows = [x for per in exits for x in per]
    sizes = []
    for q in range(n):
        sizes += [len(nodes[q])] * len(targets[q]) if targets[q] else [0]
    sizes.append(0)  # the failure state's absorb choice
    counts = np.array([len(x) for x in nodes])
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
            "margin": float(margin),
            "strip_factor": FACTOR,
            "strip_width": WIDTH,
            "time_weight": TIME_WEIGHT,
            "batch": BATCH,
        },
        seconds=0.0,
        node_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        nodes=np.concatenate(nodes),
        choice_edge=choice_edge,
        choice_node_offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        policy=np.concatenate([x for per in policies for x in per]) if rows else np.zeros(0, dtype=np.int8),
        exits=np.concatenate(rows) if rows else np.zeros((0, 3)),
    )
    object.__setattr__(abstraction, "seconds", time.perf_counter() - started)
    return abstraction
