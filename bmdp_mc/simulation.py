"""Closed-loop simulation of the continuous robot ``dx = u dt + sigma dW`` under a hybrid policy.

The core, :func:`simulate_closed_loop`, is shared by every method (BMDP here, the SMR and iMDP
baselines elsewhere) so that all are judged by the same simulator and failure rules:

* **Integration**: Euler-Maruyama with step :data:`DT` = 0.005 s (the chain's mean holding time at
  density 750 is about ``h / umax`` = 0.037 s), all runs of a batch advanced together; the controls
  are held constant over a step. Runs are reproducible for a given ``seed`` (and run count).
* **Discrete state**: each run's triangle of a triangulation of the free space is tracked (a
  barycentric test against the previous triangle, point location otherwise). A
  :class:`Discretisation` maps (point, triangle) to the method's discrete state (default: the
  triangle); when it changes the automaton reads the letter of the new discrete state. For a step
  that changes the triangle, the segment is sampled at :data:`SEGMENT_SAMPLES` points so that
  discrete states crossed within one step are read in order too.
* **Failure**: a run fails on touching an obstacle or leaving the bounds: the end point of every step
  must lie in a triangle, and every step whose end point lies in another triangle than its start
  point is tested as a segment against the free-space boundary (a step inside one triangle cannot cut a
  corner: the triangle is convex and free). Touching counts.
* **Outcome**: success when the automaton reaches an accepting state; failure when it reaches a state
  that cannot accept any more (``rejected``), on collision (``obstacle``, ``bounds``), when the
  controller has no control for a run (``uncontrolled``, e.g. a (triangle, DFA state) pair the
  product never built), or when :data:`MAX_TIME` = 1000 s of robot time pass (``timeout``).

:class:`HybridController` executes a :class:`~bmdp_mc.planning.HybridPolicy`: the product state
(triangle, DFA state) picks the action, whose local controller gives the control of the chain node
nearest to the point's nearest lattice point (as :meth:`Abstraction.control`), evaluated for all runs
at once through per-triangle lattice tables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import shapely

from .errors import BmdpError
from .region_automaton import RegionAutomaton
from .triangulation import Triangulation
from .workspace import Workspace

if TYPE_CHECKING:
    from .abstraction import Abstraction
    from .planning import HybridPolicy, Plan

__all__ = [
    "DT",
    "MAX_TIME",
    "SEGMENT_SAMPLES",
    "STATUS",
    "Controller",
    "Discretisation",
    "TriangleCells",
    "Geometry",
    "Outcome",
    "HybridController",
    "EntryCells",
    "simulate_closed_loop",
    "simulate",
    "wilson",
]

#: Euler-Maruyama time step in seconds of robot time.
DT = 0.005
#: Time cap in seconds of robot time; runs still going then count as ``timeout`` failures.
MAX_TIME = 1000.0
#: Points per step at which a triangle-changing step reads the discrete states it crosses.
SEGMENT_SAMPLES = 4
#: Status codes of a run (index = code).
STATUS: tuple[str, ...] = ("running", "success", "obstacle", "bounds", "timeout", "rejected", "uncontrolled")
_RUNNING, _SUCCESS, _OBSTACLE, _BOUNDS, _TIMEOUT, _REJECTED, _UNCONTROLLED = range(len(STATUS))


class Controller(Protocol):
    """Maps the runs' positions (m, 2), discrete states (m,), automaton states (m,) and the time to
    controls (m, 2); a row of NaN means "no control for this run" (it fails as ``uncontrolled``)."""

    def __call__(self, points: np.ndarray, cells: np.ndarray, states: np.ndarray, time: float) -> np.ndarray: ...


class Discretisation(Protocol):
    """The discrete state of a method: ``cells(points, triangles)`` and the letter of each cell."""

    def cells(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray: ...

    def letters(self, cells: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class TriangleCells:
    """The triangles themselves as discrete states, lettered by their region (0 = none, k = region k - 1)."""

    triangulation: Triangulation

    def cells(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """The triangle of each point."""
        return triangles

    def letters(self, cells: np.ndarray) -> np.ndarray:
        """Letter index of each triangle."""
        return self.triangulation.region[cells] + 1


class Geometry:
    """The free space of a workspace with a triangulation of it: tracking and the failure tests."""

    def __init__(self, workspace: Workspace, triangulation: Triangulation) -> None:
        self.workspace = workspace
        self.triangulation = triangulation
        p = triangulation.points  # (n, 3, 2), counter-clockwise
        # barycentric coordinate j vanishes on the edge opposite corner j
        a, b = np.roll(p, -1, axis=1), np.roll(p, -2, axis=1)
        area2 = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                 - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))[:, None]
        self._grad = np.stack([a[..., 1] - b[..., 1], b[..., 0] - a[..., 0]], axis=-1) / area2[..., None]
        self._const = (a[..., 0] * b[..., 1] - b[..., 0] * a[..., 1]) / area2
        self._boundary = workspace.free.boundary
        self._obstacles = shapely.union_all(list(workspace.obstacles)) if workspace.obstacles else None
        shapely.prepare(self._boundary)
        shapely.prepare(workspace.bounds)
        if self._obstacles is not None:
            shapely.prepare(self._obstacles)

    def track(self, points: np.ndarray, hint: np.ndarray) -> np.ndarray:
        """Triangle of each point (-1 outside the free space), trying the ``hint`` triangles first."""
        out = hint.copy()
        moved = np.flatnonzero(~self._inside(points, hint))
        for k in range(3):  # most steps that leave a triangle end in an edge neighbour
            if not moved.size:
                return out
            nb = self.triangulation.neighbors[hint[moved], k]
            hit = (nb >= 0) & self._inside(points[moved], np.maximum(nb, 0))
            out[moved[hit]] = nb[hit]
            moved = moved[~hit]
        if moved.size:
            out[moved] = self.triangulation.locate(points[moved])
        return out

    def _inside(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """Is each point in its triangle (barycentric coordinates >= -1e-12)?"""
        lam = np.einsum("mij,mj->mi", self._grad[triangles], points) + self._const[triangles]
        return lam.min(axis=1) >= -1e-12

    def outside_kind(self, points: np.ndarray) -> np.ndarray:
        """For points outside the free space: ``obstacle`` code inside the bounds, else ``bounds``."""
        inside = shapely.contains_xy(self.workspace.bounds, points[:, 0], points[:, 1])
        return np.where(inside, _OBSTACLE, _BOUNDS)

    def crossing(self, start: np.ndarray, end: np.ndarray) -> np.ndarray:
        """Per segment: 0 when it stays in the open free space, else the code of what it touches."""
        if not len(start):
            return np.zeros(0, dtype=np.int64)
        lines = shapely.linestrings(np.stack([start, end], axis=1))
        hit = shapely.intersects(self._boundary, lines)
        out = np.zeros(len(start), dtype=np.int64)
        if hit.any():
            obstacle = (shapely.intersects(self._obstacles, lines[hit]) if self._obstacles is not None
                        else np.zeros(int(hit.sum()), dtype=bool))
            out[hit] = np.where(obstacle, _OBSTACLE, _BOUNDS)
        return out


@dataclass(frozen=True, eq=False)
class Outcome:
    """Per-run results of a simulation: ``status`` codes (see :data:`STATUS`), end ``time`` (s), and the
    recorded ``paths`` (one (T, 2) array per recorded run, start and every step's end point)."""

    status: np.ndarray
    time: np.ndarray
    paths: list[np.ndarray]
    dt: float
    max_time: float
    seed: int | None
    extra: dict = field(default_factory=dict)

    @property
    def runs(self) -> int:
        """Number of runs."""
        return len(self.status)

    @property
    def successes(self) -> int:
        """Number of accepted runs."""
        return int(np.count_nonzero(self.status == _SUCCESS))

    def summary(self) -> dict:
        """JSON summary: runs, successes, success_rate, ci95 (Wilson), failures per kind, mean_time
        (mean robot time of the successful runs, s), dt, max_time, seed."""
        n, k = self.runs, self.successes
        counts = np.bincount(self.status, minlength=len(STATUS))
        ok = self.status == _SUCCESS
        return {
            "runs": n,
            "successes": k,
            "success_rate": k / n if n else float("nan"),
            "ci95": list(wilson(k, n)),
            "failures": {name: int(counts[i]) for i, name in enumerate(STATUS) if i > _SUCCESS},
            "mean_time": float(self.time[ok].mean()) if k else None,
            "dt": self.dt,
            "max_time": self.max_time,
            "seed": self.seed,
            **self.extra,
        }


def wilson(successes: int, runs: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if runs <= 0:
        return (0.0, 1.0)
    p = successes / runs
    denom = 1 + z * z / runs
    centre = (p + z * z / (2 * runs)) / denom
    half = z * math.sqrt(p * (1 - p) / runs + z * z / (4 * runs * runs)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def simulate_closed_loop(
    geometry: Geometry,
    controller: Controller,
    automaton: RegionAutomaton,
    start: tuple[float, float],
    *,
    discretisation: Discretisation | None = None,
    runs: int = 1000,
    seed: int | None = 0,
    dt: float = DT,
    max_time: float = MAX_TIME,
    record: int = 0,
    hold: float | None = None,
) -> Outcome:
    """Simulate ``runs`` closed-loop runs from ``start`` (see the module docstring for the rules);
    the first ``record`` runs' paths are kept. With ``hold`` (seconds, a multiple of ``dt``) the
    controller is asked only at the start of each hold period and its control is kept for the whole
    period (a sampled-data controller, as the SMR's 100 ms controls); otherwise at every step."""
    if runs < 1:
        raise BmdpError(f"runs must be at least 1, got {runs}")
    if not (dt > 0 and max_time > 0):
        raise BmdpError(f"dt and max_time must be positive, got {dt} and {max_time}")
    period = 1 if hold is None else int(round(hold / dt))
    if hold is not None and (period < 1 or abs(period * dt - hold) > 1e-9 * hold):
        raise BmdpError(f"hold must be a positive multiple of dt = {dt:g} s, got {hold!r}")
    disc = discretisation or TriangleCells(geometry.triangulation)
    sigma = float(geometry.workspace.robot.sigma)
    rng = np.random.default_rng(seed)
    x = np.tile(np.asarray(start, dtype=float), (runs, 1))
    tri = geometry.triangulation.locate(x[:1]).repeat(runs)
    if tri[0] < 0:
        raise BmdpError(f"start point ({start[0]:g}, {start[1]:g}) lies outside the free space")
    cell = np.array(disc.cells(x, tri), dtype=np.int64)  # a copy: it must not alias ``tri``
    z = automaton.table[automaton.initial, disc.letters(cell)]
    status = np.zeros(runs, dtype=np.int64)
    end = np.zeros(runs)
    _judge(automaton, z, status, np.arange(runs))
    record = min(record, runs)
    trail = [x[:record].copy()]
    active = np.flatnonzero(status == _RUNNING)
    steps = int(math.ceil(max_time / dt - 1e-9))
    scale = sigma * math.sqrt(dt)
    step = 0
    held = np.zeros((runs, 2))
    while active.size and step < steps:
        t = step * dt
        if step % period == 0:
            held[active] = controller(x[active], cell[active], z[active], t)
        step += 1
        xa = x[active]
        u = held[active]
        lost = ~np.isfinite(u).all(axis=1)
        if lost.any():
            status[active[lost]] = _UNCONTROLLED
            end[active[lost]] = t
            active, xa, u = active[~lost], xa[~lost], u[~lost]
        xn = xa + u * dt + scale * rng.standard_normal(xa.shape)
        old = tri[active]
        new = geometry.track(xn, old)
        x[active] = xn
        tri[active] = new
        end[active] = step * dt
        out = new < 0
        if out.any():
            status[active[out]] = geometry.outside_kind(xn[out])
        moved = np.flatnonzero(~out & (new != old))
        if moved.size:
            hit = geometry.crossing(xa[moved], xn[moved])
            status[active[moved[hit > 0]]] = hit[hit > 0]
            moved = moved[hit == 0]
        if hasattr(disc, "advance"):
            alive = np.flatnonzero(status[active] == _RUNNING)
            runs_ = active[alive]
            after = disc.advance(cell[runs_], xn[alive])
            change = np.flatnonzero(after != cell[runs_])
            if change.size:
                r = runs_[change]
                z[r] = automaton.table[z[r], disc.letters(after[change])]
                cell[r] = after[change]
                _judge(automaton, z, status, r)
        elif moved.size:
            _read_segment(geometry, disc, automaton, xa[moved], xn[moved], old[moved], new[moved], active[moved],
                          cell, z)
            _judge(automaton, z, status, active[moved])
        if record:
            trail.append(x[:record].copy())
        active = active[status[active] == _RUNNING]
    status[active] = _TIMEOUT
    paths = []
    if record:
        stack = np.stack(trail)  # (steps + 1, record, 2)
        last = np.rint(end[:record] / dt).astype(np.int64)
        paths = [stack[: last[r] + 1, r].copy() for r in range(record)]
    return Outcome(status=status, time=end, paths=paths, dt=dt, max_time=max_time, seed=seed)


def _judge(automaton: RegionAutomaton, z: np.ndarray, status: np.ndarray, runs: np.ndarray) -> None:
    """Mark the ``runs`` whose automaton state accepts (success) or can no longer accept (rejected)."""
    zr = z[runs]
    status[runs[automaton.accepting[zr]]] = _SUCCESS
    status[runs[automaton.rejecting[zr] & ~automaton.accepting[zr]]] = _REJECTED


def _read_segment(geometry, disc, automaton, a, b, old_tri, new_tri, runs, cell, z) -> None:
    """Advance the automaton of ``runs`` over the discrete states met along the segments ``a -> b``
    (triangles ``old_tri`` at ``a``, ``new_tri`` at ``b``)."""
    prev_tri = old_tri
    for j in range(1, SEGMENT_SAMPLES + 1):
        p = a + (j / SEGMENT_SAMPLES) * (b - a)
        tj = new_tri if j == SEGMENT_SAMPLES else geometry.track(p, prev_tri)
        ok = tj >= 0  # a sample on a shared edge may be located nowhere by rounding: skip it
        cj = np.where(ok, disc.cells(p, np.where(ok, tj, 0)), cell[runs])
        change = ok & (cj != cell[runs])
        if change.any():
            r = runs[change]
            z[r] = automaton.table[z[r], disc.letters(cj[change])]
            cell[r] = cj[change]
        prev_tri = np.where(ok, tj, prev_tri)


@dataclass(eq=False)
class EntryCells:
    """The abstraction's states as discrete states, under its switching rule
    (:meth:`~bmdp_mc.abstraction.model.Abstraction.handover`): a run's state changes only when another
    triangle takes over, to the entry state of the point where it does (the nearest entry state of
    the triangle holding the point after a corner-zone hand-over, which the abstraction leaves
    unresolved). Lettered by the region of the triangle in charge."""

    abstraction: "Abstraction"
    start_state: int
    start_triangle: int

    def __post_init__(self) -> None:
        self.owner = self.abstraction.owners(self.start_triangle)

    def cells(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """The start state (only asked at the start)."""
        return np.full(len(points), self.start_state, dtype=np.int64)

    def letters(self, cells: np.ndarray) -> np.ndarray:
        """Letter index of each state: the region of its triangle."""
        return self.abstraction.triangulation.region[self.owner[cells]] + 1

    def advance(self, cells: np.ndarray, points: np.ndarray) -> np.ndarray:
        """The states after a step that ended at ``points``; failures are left to the geometry."""
        A = self.abstraction
        nxt, edge, resolved = A.handover(self.owner[cells], points)
        out = cells.copy()
        moved = (nxt != self.owner[cells]) & (nxt != A.failure)
        ok = np.flatnonzero(moved & resolved)
        if len(ok):
            out[ok] = A.states_at(nxt[ok], edge[ok], points[ok])
        for i in np.flatnonzero(moved & ~resolved):
            if A.actions(int(nxt[i])):
                out[i] = A.entry_state(int(nxt[i]), points[i])
        return out


class HybridController:
    """The controller of a hybrid policy on an abstraction (see the module docstring).

    ``choice[s, z]`` is the controller index (into the abstraction's per-triangle controller arrays)
    for product state (s, z), -1 where the product has no such state (NaN control) or it is absorbing.
    """

    def __init__(self, abstraction: "Abstraction", policy: "HybridPolicy", which: str = "pessimistic") -> None:
        A = abstraction
        local = policy.policy(which).choice
        self.start_triangle = int(A.locate(np.asarray(policy.start, dtype=float)[None])[0])
        owner = A.owners(self.start_triangle)
        tri = owner[np.minimum(policy.model_state, len(owner) - 1)]
        glob = np.where((local >= 0) & (tri >= 0), A.triangle_choice_offsets[np.maximum(tri, 0)] + local, -1)
        self.owner = owner
        self.choice = policy.dense(glob, A.imdp.num_states, fill=-1)
        self.directions = A.directions
        self.node_policy = A.policy
        self.first = A.choice_node_offsets[:-1]
        self.count = np.diff(A.choice_node_offsets)
        self._lattice_tables(A)

    def _lattice_tables(self, A: "Abstraction") -> None:
        """Per triangle, over its domain's lattice bounding box (one point of margin): nearest node."""
        h = float(A.options["h"])
        origin = np.asarray(A.options["origin"], dtype=float)
        self.origin = origin
        self.scale = 1.0 / h  # world -> lattice: (x - origin) / h
        n = A.num_triangles
        lo = np.zeros((n, 2), dtype=np.int64)
        shape = np.zeros((n, 2), dtype=np.int64)
        tables = []
        for q in range(n):
            corners = (A.domain(q) - origin) * self.scale
            a = np.floor(corners.min(axis=0)).astype(np.int64) - 1
            b = np.ceil(corners.max(axis=0)).astype(np.int64) + 1
            ii, jj = np.meshgrid(np.arange(a[0], b[0] + 1), np.arange(a[1], b[1] + 1), indexing="ij")
            grid = np.stack([ii.ravel(), jj.ravel()], axis=1).astype(float)
            tables.append(A.nearest_node(q, origin + grid * h))
            lo[q], shape[q] = a, b - a + 1
        self.lo, self.shape = lo, shape
        self.offset = np.concatenate([[0], np.cumsum(shape[:, 0] * shape[:, 1])])[:-1]
        self.table = np.concatenate(tables).astype(np.int64)

    def nodes(self, points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
        """Index within its triangle of the node whose control applies at each point."""
        ij = np.rint((points - self.origin) * self.scale).astype(np.int64) - self.lo[triangles]
        np.clip(ij, 0, self.shape[triangles] - 1, out=ij)
        return self.table[self.offset[triangles] + ij[:, 0] * self.shape[triangles, 1] + ij[:, 1]]

    def __call__(self, points: np.ndarray, cells: np.ndarray, states: np.ndarray, time: float) -> np.ndarray:
        """Controls (m, 2) of the runs at ``points`` in abstract states ``cells`` with DFA states ``states``."""
        choice = self.choice[cells, states]
        out = np.full(points.shape, np.nan)
        ok = choice >= 0
        c = choice[ok]
        has = self.count[c] > 0  # the ``idle`` choice of a triangle without free neighbours: no control
        local = self.nodes(points[ok], self.owner[cells[ok]])
        u = np.zeros((len(c), 2))
        u[has] = self.directions[self.node_policy[self.first[c[has]] + local[has]]]
        out[ok] = u
        return out


def simulate(
    abstraction: "Abstraction",
    policy: "HybridPolicy | Plan",
    *,
    which: str = "pessimistic",
    runs: int = 1000,
    seed: int | None = 0,
    dt: float = DT,
    max_time: float = MAX_TIME,
    record: int = 0,
) -> Outcome:
    """Closed-loop runs of the abstraction's robot under policy ``which`` of a plan or policy file,
    from the plan's start point."""
    hybrid = getattr(policy, "hybrid", policy)
    controller = HybridController(abstraction, hybrid, which)
    geometry = Geometry(abstraction.workspace, abstraction.triangulation)
    cells = EntryCells(abstraction, abstraction.start_state, controller.start_triangle)
    return simulate_closed_loop(
        geometry, controller, RegionAutomaton.from_policy(hybrid), hybrid.start, discretisation=cells,
        runs=runs, seed=seed, dt=dt, max_time=max_time, record=record,
    )
