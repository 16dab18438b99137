"""The stochastic motion roadmap (SMR) baseline of the paper: a sampled point MDP of the robot, its
product with a co-safe LTL task's DFA, the maximal-probability policy and its closed-loop simulation.

Roadmap (:func:`build_roadmap`)
-------------------------------
* **States**: ``round(density * area)`` points drawn uniformly in the free space (rejection sampling in
  the bounding box, seeded), numbered in a row-band order for locality; plus one absorbing
  ``failure`` state (index ``n``).
* **Controls**: :data:`DIRECTIONS` unit directions (E, NE, N, ..., SE) at speed ``umax``, each held for
  ``hold`` = 100 ms.
* **Failure probability** of a (state, control): the probability that the continuous path of
  ``dx = u dt + sigma dW`` over the hold touches the free-space boundary, computed in closed form
  rather than sampled. For each boundary edge within ``umax * hold + TAIL * sigma * sqrt(hold)`` of the
  state, the half-plane bounded by the line through the edge's nearest point ``b``, normal to
  ``x0 - b``, contains the edge; a path touches the edge only if it enters that half-plane, which a
  Brownian motion with drift does with probability
  ``Phi((-d - mu T) / (sigma sqrt T)) + exp(-2 mu d / sigma^2) Phi((-d + mu T) / (sigma sqrt T))``
  (``d = |x0 - b|``, ``mu`` the control's component along the normal, ``T = hold``). The failure
  probability is the sum over those edges (at most 1): exact at a straight wall, an upper bound near
  corners and where several edges are near. Edges farther away are reached with probability below
  1e-15 and are left out, as are sums below :data:`NEGLIGIBLE`.
* **Where the survivors go**: ``samples`` end points drawn exactly from the Gaussian
  ``N(x0 + u T, sigma^2 T I)``, each weighted by its probability of not touching: the product over the
  near edges of ``1 - exp(-2 d0 d1 / (sigma^2 T))`` (the Brownian-bridge crossing probability of the
  half-plane given both end points, 1 when the end point is inside it). The survival probability is
  shared among the end points' nearest sampled states (scipy's cKDTree) in proportion to these weights
  (duplicate end states merged). When every end point of a (state, control) has weight 0 its whole
  mass goes to ``failure``.
* **Storage**: CSR over the ``n * k`` choices (state ``s``, control ``a`` is choice ``s * k + a``), int32
  successors and float64 probabilities; :attr:`Roadmap.mdp` gives the same MDP as an
  :class:`~bmdp_mc.imdp.IMDP` (labels: each region's name on the sampled states inside it, and
  ``failure``) on demand. Results are reproducible for a given ``seed`` (every batch of :data:`BATCH`
  states draws from its own stream).

Policy (:func:`plan_smr`)
-------------------------
The product of the roadmap with the spec's DFA reads the label of the state entered (the initial
product state is ``(s0, delta(z0, L(s0)))``, ``s0`` the sampled state nearest the start) and is solved
for maximal reachability of acceptance, without being built as a whole: the DFA's states are grouped
into strongly connected components (of the DFA restricted to the region letters) and solved one
component at a time, the components nearest acceptance first. The block of a component ``C`` is the
roadmap over ``C``: a transition into ``(s', z')`` with ``z'`` outside ``C`` has a known value
``V(s', z')`` and becomes two branches, to an absorbing ``win`` with probability ``p V`` and to ``lose``
with ``p (1 - V)`` (``failure`` goes to ``lose``); the block's maximal probability of ``win``
(:func:`~bmdp_mc.solvers.solve`, exact qualitative analysis and a policy that attains
its value) is the product's value on ``C``. Only one block is held at a time (for phiG and phiS every
component is a single DFA state, so a block is the size of the roadmap). Values and actions are
computed for every pair ``(s, z)``; the number of pairs reachable from the initial product state is
reported as ``product_states``.

Simulation (:func:`simulate_smr`)
---------------------------------
The continuous robot is simulated by the main job's simulator
(:func:`~bmdp_mc.simulation.simulate_closed_loop`, same Euler-Maruyama step, failure and time-out
rules) with the same DFA rule as the BMDP runs: the DFA reads the region the robot actually enters
(the triangulation conforms to the regions), so success means the same for every method. The control
at the start of each 100 ms hold (the roadmap's ``hold``; the simulator keeps it for the whole period) is
the SMR action of the nearest sampled state ``s`` in the run's current DFA state ``z``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Mapping

import numpy as np
import scipy.sparse as sp
import shapely
from scipy.sparse.csgraph import breadth_first_order, connected_components
from scipy.spatial import cKDTree
from scipy.special import log_ndtr, ndtr, ndtri_exp

from ..abstraction.build import DEFAULT_DENSITY
from ..errors import BmdpError
from ..imdp import IMDP
from ..methods import Context, Row
from ..progress import activity, progress_bar
from ..region_automaton import RegionAutomaton, region_automaton
from ..simulation import Geometry, Outcome, simulate_closed_loop
from ..solvers import IVI, Problem, solve
from ..triangulation import Triangulation, triangulate
from ..workspace import Workspace, load_workspace

__all__ = [
    "DEFAULT_SAMPLES",
    "HOLD",
    "DIRECTIONS",
    "BATCH",
    "TAIL",
    "NEGLIGIBLE",
    "SmrError",
    "Roadmap",
    "SmrPlan",
    "SmrController",
    "build_roadmap",
    "crossing_probability",
    "plan_smr",
    "simulate_smr",
    "main_job_rows",
]

#: Monte Carlo end points per (state, control).
DEFAULT_SAMPLES = 20
#: Duration a control is held in the roadmap, seconds.
HOLD = 0.1
#: Control names, counter-clockwise from east; direction k has angle k * 45 degrees.
DIRECTIONS: tuple[str, ...] = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
#: Sampled states per Monte Carlo batch (each batch has its own random stream).
BATCH = 2048
#: Edges farther than ``umax * hold + TAIL * sigma * sqrt(hold)`` from a state are not considered.
TAIL = 12.0
#: Failure probabilities of a (state, control) below this are taken as 0.
NEGLIGIBLE = 1e-15
_FAILURE_ACTION = "stay"
#: Peak bytes per possible transition while the roadmap is built (merge keys, weights, the CSR arrays).
_BUILD_BYTES = 24
#: Peak bytes per roadmap transition and DFA state of a block while it is solved (the block's IMDP and
#: the solver's arrays; about 75 measured on the warehouse).
_SOLVE_BYTES = 100


class SmrError(BmdpError, ValueError):
    """Roadmap options that cannot give an SMR (the message names the culprit)."""


@dataclass(frozen=True, eq=False)
class Roadmap:
    """A stochastic motion roadmap: ``points`` (n, 2) sampled states, their ``region`` index (-1: none),
    and the point MDP over states ``0..n-1`` plus ``failure`` = n in CSR form: choice ``s * k + a``
    (``k`` = len(:data:`DIRECTIONS`)) has the branches ``branch_offsets[c]:branch_offsets[c + 1]`` of
    ``successors`` (int32, ascending) and ``probabilities``; ``initial``: the sampled state nearest the
    start; ``seconds``: build time."""

    workspace: Workspace
    points: np.ndarray
    region: np.ndarray
    branch_offsets: np.ndarray
    successors: np.ndarray
    probabilities: np.ndarray
    initial: int
    options: dict
    seconds: float

    @property
    def num_points(self) -> int:
        """Number of sampled states (the failure state not counted)."""
        return len(self.points)

    @property
    def failure(self) -> int:
        """Index of the absorbing failure state."""
        return len(self.points)

    @property
    def num_transitions(self) -> int:
        """Branches of the point MDP (the failure state's self-loop included)."""
        return len(self.successors) + 1

    @cached_property
    def mdp(self) -> IMDP:
        """The roadmap as a point :class:`~bmdp_mc.imdp.IMDP`: the sampled states' choices in
        :data:`DIRECTIONS` order, one ``stay`` self-loop at ``failure``; labels: the regions and ``failure``."""
        n, k = self.num_points, len(DIRECTIONS)
        m = n * k
        ws = self.workspace
        labels = {name: np.append(self.region == i, False) for i, name in enumerate(ws.region_names)}
        labels["failure"] = np.arange(n + 1) == n
        prob = np.append(self.probabilities, 1.0)
        return IMDP(
            choice_offsets=np.append(np.arange(0, m + 1, k), m + 1),
            branch_offsets=np.append(self.branch_offsets, len(self.successors) + 1),
            successors=np.append(self.successors, n),
            lower=prob,
            upper=prob,
            action_names=DIRECTIONS + (_FAILURE_ACTION,),
            choice_actions=np.append(np.tile(np.arange(k), n), k),
            labels=labels,
            initial=self.initial,
        )


# ---------------------------------------------------------------------------------------- roadmap
def crossing_probability(distance: np.ndarray, drift: np.ndarray, sigma: float, hold: float) -> np.ndarray:
    """Probability that ``d + drift * t + sigma W_t`` reaches 0 for some ``t <= hold`` (``distance`` d > 0,
    ``drift`` positive away from 0): the first-passage law of a Brownian motion with drift."""
    d, mu = np.asarray(distance, dtype=float), np.asarray(drift, dtype=float)
    scale = sigma * math.sqrt(hold)
    direct = ndtr((-d - mu * hold) / scale)
    reflected = np.exp(-2.0 * mu * d / (sigma * sigma) + log_ndtr((-d + mu * hold) / scale))
    return np.minimum(direct + reflected, 1.0)


def build_roadmap(
    workspace: Workspace | str,
    *,
    density: float = DEFAULT_DENSITY,
    samples: int = DEFAULT_SAMPLES,
    hold: float = HOLD,
    seed: int = 0,
    jobs: int | None = None,
    progress: bool | Callable[[int, int], None] = False,
) -> Roadmap:
    """The SMR of a workspace (or the path of its JSON file); ``jobs``: threads of the nearest-neighbour
    queries (default: all cores); ``progress`` is called ``(done, total)`` after each batch of states
    (True: a bar on stderr)."""
    started = time.perf_counter()
    ws = workspace if isinstance(workspace, Workspace) else load_workspace(workspace)
    _check_options(density, samples, hold, seed)
    if jobs is not None and not (isinstance(jobs, int) and jobs >= 1):
        raise SmrError(f"jobs must be a positive integer, got {jobs!r}")
    workers = -1 if jobs is None else jobs
    report = progress_bar("smr roadmap") if progress is True else (progress or None)
    count = int(round(density * ws.free.area))
    if count < 1:
        raise SmrError(f"density {density:g} gives no sampled state on a free area of {ws.free.area:.4g}")
    k = len(DIRECTIONS)
    _check_memory(_BUILD_BYTES * count * k * (samples + 1),
                  f"the SMR roadmap at density {density:g} with {samples} samples ({count} states)")
    points = _sample_free(ws, count, np.random.default_rng([seed, 0]))
    n = len(points)
    tree = cKDTree(points)
    dynamics = _Dynamics(ws, hold, samples)
    total = -(-n // BATCH)
    keys, weights = [], []
    for b, lo in enumerate(range(0, n, BATCH)):
        x0 = points[lo:lo + BATCH]
        end, share, fail = dynamics.transitions(x0, np.random.default_rng([seed, 1, b]))
        kept = share > 0
        choice = lo * k + np.arange(share.size) // samples  # global (state, control) index of each sample
        succ = tree.query(end[kept], workers=workers)[1]
        failing = np.flatnonzero(fail > 0)
        key = np.concatenate([choice[kept] * (n + 1) + succ, (lo * k + failing) * (n + 1) + n])
        key, inverse = np.unique(key, return_inverse=True)
        keys.append(key)
        weights.append(np.minimum(np.bincount(inverse.reshape(-1), np.concatenate([share[kept], fail[failing]]),
                                              minlength=len(key)), 1.0))  # rounding
        if report:
            report(b + 1, total)
    key = np.concatenate(keys)
    del keys
    branch_offsets = np.zeros(n * k + 1, dtype=np.int64)
    np.cumsum(np.bincount(key // (n + 1), minlength=n * k), out=branch_offsets[1:])
    successors = (key % (n + 1)).astype(np.int32)
    del key
    region = ws.region_of(points)
    start = int(tree.query(np.asarray(ws.start, dtype=float))[1])
    options = {"density": float(density), "samples": int(samples), "hold": float(hold), "seed": int(seed)}
    return Roadmap(ws, points, region, branch_offsets, successors, np.concatenate(weights), start, options,
                   time.perf_counter() - started)


def _sample_free(ws: Workspace, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points uniform in the free space, sorted by row band (height 0.5) then x."""
    x0, y0, x1, y1 = ws.free.bounds
    fraction = ws.free.area / ((x1 - x0) * (y1 - y0))
    chunks, have = [], 0
    while have < count:
        draw = int((count - have) / fraction * 1.1) + 64
        p = rng.uniform((x0, y0), (x1, y1), size=(draw, 2))
        p = p[ws.in_free(p)]
        chunks.append(p)
        have += len(p)
    p = np.concatenate(chunks)[:count]
    return p[np.lexsort((p[:, 0], np.floor((p[:, 1] - y0) / 0.5)))]


def _boundary_edges(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """Start points and vectors (e, 2) of the free-space boundary's edges (zero-length ones dropped)."""
    starts, vectors = [], []
    for part in shapely.get_parts(ws.free.boundary):
        c = shapely.get_coordinates(part)
        starts.append(c[:-1])
        vectors.append(np.diff(c, axis=0))
    a, v = np.concatenate(starts), np.concatenate(vectors)
    keep = (v ** 2).sum(axis=1) > 0
    return a[keep], v[keep]


class _Dynamics:
    """One hold of ``dx = u dt + sigma dW`` under the roadmap's controls near the free-space boundary."""

    def __init__(self, ws: Workspace, hold: float, samples: int) -> None:
        self.sigma, self.umax, self.hold, self.samples = float(ws.robot.sigma), float(ws.robot.umax), hold, samples
        self.controls = _controls(self.umax)
        self.edge_start, self.edge_vector = _boundary_edges(ws)
        self.reach = self.umax * hold + TAIL * self.sigma * math.sqrt(hold)

    def transitions(self, x0: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For B states: end points (B * k * samples, 2) in (state, control, sample) order, each sample's
        probability mass (its share of the survival probability), and the failure probability (B * k,)."""
        B, k, m, T = len(x0), len(self.controls), self.samples, self.hold
        scale = self.sigma * math.sqrt(T)
        end = x0[:, None, None, :] + (self.controls * T)[None, :, None, :] + scale * rng.standard_normal((B, k, m, 2))
        fail = np.zeros((B, k))
        alive = np.ones((B, k, m))
        state, foot, normal, dist = self._near_edges(x0)
        if state.size:
            drift = normal @ self.controls.T  # (P, k): control component away from the edge
            np.add.at(fail, state, crossing_probability(dist[:, None], drift, self.sigma, T))
            first = np.flatnonzero(np.r_[True, state[1:] != state[:-1]])
            closest = np.lexsort((dist, state))[first]  # each state's nearest edge
            self._truncate(end, x0, state[closest], foot[closest], normal[closest], rng)
            d1 = np.einsum("pkmd,pd->pkm", end[state] - foot[:, None, None, :], normal)
            with np.errstate(over="ignore", under="ignore"):
                survive = np.where(d1 > 0, -np.expm1(-2.0 * dist[:, None, None] * np.maximum(d1, 0.0) / scale ** 2), 0.0)
            alive[state[first]] = np.multiply.reduceat(survive, first, axis=0)
        fail[fail < NEGLIGIBLE] = 0.0
        np.minimum(fail, 1.0, out=fail)
        total = alive.sum(axis=2)
        lost = total <= 0
        fail[lost] = 1.0
        share = np.where(lost[..., None], 0.0, alive * ((1.0 - fail) / np.where(lost, 1.0, total))[..., None])
        return end.reshape(-1, 2), share.reshape(-1), fail.reshape(-1)

    def _truncate(self, end: np.ndarray, x0: np.ndarray, state: np.ndarray, foot: np.ndarray, normal: np.ndarray,
                  rng: np.random.Generator) -> None:
        """Redraw, in place, the component along ``normal`` of the end points of ``state`` from the
        Gaussian conditioned on the free side of the line through ``foot`` (inverse-CDF sampling)."""
        T = self.hold
        scale = self.sigma * math.sqrt(T)
        mean = ((x0[state] - foot) * normal).sum(axis=1)[:, None] + T * (normal @ self.controls.T)  # (G, k)
        old = np.einsum("gkmd,gd->gkm", end[state] - foot[:, None, None, :], normal)
        u = 1.0 - rng.random(old.shape)  # in (0, 1]
        new = mean[..., None] - scale * ndtri_exp(np.log(u) + log_ndtr(mean / scale)[..., None])
        end[state] += (new - old)[..., None] * normal[:, None, None, :]

    def _near_edges(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(state, nearest edge point, unit normal towards the state, distance) of every (state, edge)
        pair within reach, sorted by state; an edge end point shared by two edges counts once."""
        a, v = self.edge_start, self.edge_vector
        chunk = max(1, 1_000_000 // len(a))  # (states x edges) pairs tested at once
        found = [np.zeros((0, 3))]
        for lo in range(0, len(x0), chunk):
            x = x0[lo:lo + chunk]
            t = np.clip(np.einsum("bed,ed->be", x[:, None, :] - a[None], v) / (v ** 2).sum(axis=1), 0.0, 1.0)
            foot = a[None] + t[..., None] * v[None]  # (b, e, 2)
            gap = x[:, None, :] - foot
            state, edge = np.nonzero(np.hypot(gap[..., 0], gap[..., 1]) <= self.reach)
            found.append(np.column_stack([state + lo, foot[state, edge]]))
        rows = np.unique(np.concatenate(found), axis=0)  # sorted by state
        if not len(rows):
            return np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
        state = rows[:, 0].astype(np.int64)
        foot = rows[:, 1:]
        gap = x0[state] - foot
        dist = np.maximum(np.hypot(gap[:, 0], gap[:, 1]), 1e-300)
        return state, foot, gap / dist[:, None], dist


# ---------------------------------------------------------------------------------------- policy
@dataclass(frozen=True, eq=False)
class SmrPlan:
    """The SMR policy of a spec: ``values[s, z]`` the maximal probability of acceptance from the product
    pair ``(s, z)`` (``s`` over the sampled states and ``failure``), ``action[s, z]`` the chosen control
    (index into :data:`DIRECTIONS`; -1 for accepting and rejecting DFA states), the ``initial`` pair, the
    number of ``product_states`` reachable from it, the simulator's automaton over region letters, and
    ``seconds`` {dfa, product, solve}."""

    spec: str
    roadmap: Roadmap
    values: np.ndarray
    action: np.ndarray
    initial: tuple[int, int]
    product_states: int
    automaton: RegionAutomaton
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def value(self) -> float:
        """The SMR's probability of acceptance at the start (the initial product pair)."""
        return float(self.values[self.initial])

    @property
    def policy_seconds(self) -> float:
        """dfa + product + solve, as for the BMDP policies."""
        return self.seconds["dfa"] + self.seconds["product"] + self.seconds["solve"]


def plan_smr(roadmap: Roadmap, spec: str) -> SmrPlan:
    """The maximal-probability SMR policy of the co-safe LTL ``spec`` over the workspace's regions."""
    t0 = time.perf_counter()
    dfa, automaton = region_automaton(spec, roadmap.workspace.region_names)
    table, accepting, dead = automaton.table, automaton.accepting, automaton.rejecting
    Z = len(table)
    components = _components(table, accepting)
    t1 = time.perf_counter()

    n = roadmap.num_points
    letter = np.append(roadmap.region + 1, 0)  # failure: no region
    s0 = roadmap.initial
    initial = (s0, int(table[dfa.initial, letter[s0]]))
    reached = _reachable(_state_graph(roadmap), table, letter, components, accepting | dead, initial)
    t2 = time.perf_counter()

    _check_memory(_SOLVE_BYTES * roadmap.num_transitions * max(len(b) for b in components),
                  f"solving the SMR product of {spec!r} ({roadmap.num_transitions} roadmap transitions)")
    values = np.zeros((n + 1, Z))
    values[:, accepting] = 1.0
    values[n, :] = accepting  # failure: absorbing, so only an accepting DFA state there has value 1
    action = np.full((n, Z), -1, dtype=np.int8)
    for block in components:
        if accepting[block[0]] or dead[block[0]]:
            continue
        model = _block_model(roadmap, table, letter, block, values)
        solution = solve(Problem.reach(model, np.arange(model.num_states) == len(block) * n),
                         IVI(precision=1e-10))  # as accurate as before
        for i, z in enumerate(block):
            values[:n, z] = solution.values[i * n:(i + 1) * n]
            action[:, z] = solution.policy[i * n:(i + 1) * n]
        del model, solution
    t3 = time.perf_counter()
    seconds = {"dfa": t1 - t0, "product": t2 - t1, "solve": t3 - t2}
    return SmrPlan(spec, roadmap, values, action, initial, reached, automaton, seconds)


def _components(table: np.ndarray, accepting: np.ndarray) -> list[list[int]]:
    """The DFA's strongly connected components (accepting states absorbing) ordered so that every
    component comes after those it can move to."""
    Z, L = table.shape
    src = np.repeat(np.arange(Z), L)
    dst = table.ravel()
    keep = ~accepting[src] & (src != dst)
    step = sp.csr_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(Z, Z))
    count, label = connected_components(step, directed=True, connection="strong")
    members = [np.flatnonzero(label == c).tolist() for c in range(count)]
    moves = {(int(label[a]), int(label[b])) for a, b in zip(src[keep], dst[keep]) if label[a] != label[b]}
    order, done = [], set()

    def visit(c: int) -> None:  # post-order: successors first
        done.add(c)
        for a, b in moves:
            if a == c and b not in done:
                visit(b)
        order.append(c)

    for c in range(count):
        if c not in done:
            visit(c)
    return [members[c] for c in order]


def _state_graph(roadmap: Roadmap) -> sp.csr_matrix:
    """(n+1, n+1) boolean successor graph of the roadmap's states (any control), failure a self-loop."""
    n, k = roadmap.num_points, len(DIRECTIONS)
    counts = np.add.reduceat(np.diff(roadmap.branch_offsets), np.arange(0, n * k, k)) if n else np.zeros(0, int)
    indptr = np.zeros(n + 2, dtype=np.int64)
    np.cumsum(np.append(counts, 1), out=indptr[1:])
    indices = np.append(roadmap.successors, np.int32(n))
    graph = sp.csr_matrix((np.ones(len(indices), dtype=bool), indices, indptr), shape=(n + 1, n + 1))
    graph.sum_duplicates()
    return graph


def _reachable(graph: sp.csr_matrix, table: np.ndarray, letter: np.ndarray, components: list[list[int]],
               stop: np.ndarray, initial: tuple[int, int]) -> int:
    """Number of product pairs ``(s, z)`` reachable from ``initial`` (pairs with a ``stop`` DFA state are
    reached but not expanded)."""
    N, Z = graph.shape[0], len(table)
    entry = np.zeros((Z, N), dtype=bool)
    entry[initial[1], initial[0]] = True
    seen = np.zeros((Z, N), dtype=bool)
    for block in reversed(components):  # a component is entered only from those listed after it
        changed = True
        while changed:
            changed = False
            for z in block:
                new = np.flatnonzero(entry[z] & ~seen[z])
                if not new.size:
                    continue
                changed = True
                if stop[z]:
                    seen[z, new] = True
                    continue
                znext = table[z, letter]
                reached = _search(graph, znext == z, new)
                reached = reached[~seen[z, reached]]
                seen[z, reached] = True
                succ = graph[reached].indices
                out = znext[succ] != z
                entry[znext[succ[out]], succ[out]] = True
    return int(seen.sum())


def _search(graph: sp.csr_matrix, allowed: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """The states reachable from ``sources`` in ``graph`` through edges into ``allowed`` states."""
    N = graph.shape[0]
    keep = allowed[graph.indices]
    kept = np.concatenate([[0], np.cumsum(keep)])
    counts = kept[graph.indptr[1:]] - kept[graph.indptr[:-1]]
    indptr = np.zeros(N + 2, dtype=np.int64)
    np.cumsum(np.append(counts, len(sources)), out=indptr[1:])
    indices = np.concatenate([graph.indices[keep], sources.astype(graph.indices.dtype)])
    inside = sp.csr_matrix((np.ones(len(indices), dtype=bool), indices, indptr), shape=(N + 1, N + 1))
    order = breadth_first_order(inside, N, directed=True, return_predecessors=False)
    return np.sort(order[order < N])


def _block_model(roadmap: Roadmap, table: np.ndarray, letter: np.ndarray, block: list[int],
                 values: np.ndarray) -> IMDP:
    """The point MDP of the product restricted to the DFA states ``block``: states ``i * n + s`` for
    the i-th DFA state of the block, then ``win`` and ``lose`` (absorbing); leaving the block to
    ``(s', z')`` is ``win`` with probability ``p * values[s', z']`` and ``lose`` with the rest. A
    choice's branches are its staying ones in the roadmap's order, then ``win``, then ``lose``."""
    n, k = roadmap.num_points, len(DIRECTIONS)
    c, nk = len(block), n * k
    m = c * nk
    win, lose = c * n, c * n + 1
    position = np.full(len(table), -1, dtype=np.int32)
    position[block] = np.arange(c, dtype=np.int32)
    base_succ, prob, base_offsets = roadmap.successors, roadmap.probabilities, roadmap.branch_offsets
    base_choice = np.repeat(np.arange(nk, dtype=np.int32), np.diff(base_offsets))
    stays, won, lost = [], np.zeros(m), np.zeros(m)
    for i, z in enumerate(block):
        where_state = position[table[z, letter]]  # block position of the DFA state entered, -1: leaves
        where_state[n] = -2  # failure
        where = where_state[base_succ]
        leave = np.flatnonzero(where < 0)
        value = np.where(where[leave] == -1, values[base_succ[leave], table[z, letter[base_succ[leave]]]], 0.0)
        won[i * nk:(i + 1) * nk] = np.bincount(base_choice[leave], prob[leave] * value, minlength=nk)
        lost[i * nk:(i + 1) * nk] = np.bincount(base_choice[leave], prob[leave] * (1.0 - value), minlength=nk)
        stays.append((np.flatnonzero(where >= 0), where))
        del leave, value
    np.minimum(won, 1.0, out=won)  # rounding
    np.minimum(lost, 1.0, out=lost)
    has_win, has_lose = won > 0, lost > 0
    kept = np.concatenate([np.diff(np.concatenate([[0], np.cumsum(where >= 0)])[base_offsets]) for _, where in stays])
    branch_offsets = np.zeros(m + 3, dtype=np.int64)
    np.cumsum(kept + has_win + has_lose, out=branch_offsets[1:m + 1])
    branch_offsets[m + 1:] = branch_offsets[m] + np.array([1, 2])
    succ = np.empty(int(branch_offsets[-1]), dtype=np.int64)
    p = np.empty(len(succ))
    before = np.concatenate([[0], np.cumsum(kept)])  # staying branches of the earlier choices
    for i, (index, where) in enumerate(stays):
        # the r-th staying branch overall (of choice ch) goes to branch_offsets[ch] + r - before[ch]
        ch = base_choice[index].astype(np.int64) + i * nk
        slot = np.arange(before[i * nk], before[i * nk] + len(index)) + (branch_offsets[ch] - before[ch])
        su = where[index].astype(np.int64) * n + base_succ[index]
        pr = prob[index]
        if c > 1:  # successors in other DFA states of the block: sort within the choice
            order = np.lexsort((su, ch))
            su, pr = su[order], pr[order]
        succ[slot], p[slot] = su, pr
        stays[i] = None
        del ch, slot, su, pr
    del base_choice
    last = branch_offsets[1:m + 1] - 1  # lose in the last slot, win just before it
    w = last - has_lose
    succ[w[has_win]], p[w[has_win]] = win, won[has_win]
    succ[last[has_lose]], p[last[has_lose]] = lose, lost[has_lose]
    succ[-2:], p[-2:] = (win, lose), 1.0
    return IMDP(
        choice_offsets=np.concatenate([np.arange(0, m + 1, k), [m + 1, m + 2]]),
        branch_offsets=branch_offsets,
        successors=succ,
        lower=p,
        upper=p,
        action_names=DIRECTIONS + (_FAILURE_ACTION,),
        choice_actions=np.concatenate([np.tile(np.arange(k), c * n), [k, k]]),
        initial=0,
    )


class SmrController:
    """The closed-loop controller of an SMR policy: the action of the nearest sampled state in the
    run's DFA state."""

    def __init__(self, plan: SmrPlan) -> None:
        self.controls = _controls(float(plan.roadmap.workspace.robot.umax))
        self.tree = cKDTree(plan.roadmap.points)
        self.action = plan.action

    def __call__(self, points: np.ndarray, cells: np.ndarray, states: np.ndarray, time: float) -> np.ndarray:
        """Controls (m, 2) of the runs at ``points`` in DFA ``states``; NaN where a DFA state has no action."""
        out = np.full(points.shape, np.nan)
        if len(points):
            act = self.action[self.tree.query(points)[1], states]
            ok = act >= 0
            out[ok] = self.controls[act[ok]]
        return out


def simulate_smr(
    plan: SmrPlan,
    *,
    triangulation: Triangulation | None = None,
    runs: int = 1000,
    seed: int | None = 0,
    record: int = 0,
) -> Outcome:
    """Closed-loop runs of the continuous robot under the SMR policy from the workspace's start, with
    the main job's simulator; ``triangulation`` (default: the workspace's) tracks the robot."""
    ws = plan.roadmap.workspace
    geometry = Geometry(ws, triangulation if triangulation is not None else triangulate(ws))
    return simulate_closed_loop(geometry, SmrController(plan), plan.automaton, ws.start,
                                runs=runs, seed=seed, record=record, hold=plan.roadmap.options["hold"])


# ---------------------------------------------------------------------------------------- main job
def main_job_rows(context: Context, specs: Mapping[str, str]) -> list[Row]:
    """The main job's ``smr`` rows (``bmdp-mc run --with-smr``): one roadmap at the job's density, then
    per named spec its policy and ``context.runs`` simulated runs (seed ``context.seed + i`` for the i-th
    spec, as for the BMDP rows). ``abstraction_seconds``: the roadmap
    build; ``policy_seconds``: dfa + product + solve; ``lower == upper``: the SMR's value at the start."""
    ws = context.workspace
    context.log(f"smr: building the roadmap of {ws.name} at density {context.density:g}")
    roadmap = build_roadmap(ws, density=context.density, seed=context.seed, jobs=context.jobs,
                            progress=sys.stderr.isatty())
    context.log(f"smr: {roadmap.num_points} states, {roadmap.num_transitions} transitions "
                f"in {roadmap.seconds:.2f} s")
    tri = triangulate(ws, triangles=context.triangles)  # the abstraction's: the same robot tracking
    rows = []
    for index, (name, spec) in enumerate(specs.items()):
        with activity(f"smr {name} plan"):
            plan = plan_smr(roadmap, spec)
        context.log(f"smr {name}: planned in {plan.policy_seconds:.2f} s, {plan.product_states} product "
                    f"states, value {plan.value:.6g}")
        # seed + index, as for the BMDP rows: independent samples per spec (the specs' routes may coincide)
        with activity(f"smr {name} simulate {context.runs} runs"):
            summary = simulate_smr(plan, triangulation=tri, runs=context.runs, seed=context.seed + index).summary()
        context.log(f"smr {name}: success {summary['successes']}/{summary['runs']}, failures {summary['failures']}")
        rows.append(Row(
            method="smr", spec=name, abstraction_seconds=roadmap.seconds, policy_seconds=plan.policy_seconds,
            success_rate=summary["success_rate"], lower=plan.value, upper=plan.value,
            extra={"formula": spec, "ci95": summary["ci95"], "failures": summary["failures"],
                   "mean_time": summary["mean_time"], "runs": summary["runs"], "states": roadmap.num_points,
                   "transitions": roadmap.num_transitions, "samples": roadmap.options["samples"],
                   "policy_seconds_parts": dict(plan.seconds), "product_states": plan.product_states},
        ))
        del plan
    return rows


def _controls(umax: float) -> np.ndarray:
    """(8, 2) velocities of :data:`DIRECTIONS` at speed ``umax``."""
    angle = np.arange(len(DIRECTIONS)) * (math.pi / 4)
    return umax * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def _check_memory(need: float, what: str) -> None:
    """Refuse work whose estimated peak ``need`` (bytes) exceeds the memory available (Linux's
    ``MemAvailable``; no check where it cannot be read)."""
    try:
        with open("/proc/meminfo") as f:
            available = next(int(line.split()[1]) * 1024 for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError, IndexError):
        return
    if need > available:
        raise SmrError(f"{what} would need about {need / 1e9:.1f} GB of memory, {available / 1e9:.1f} GB are "
                       f"available; lower the density or the samples")


def _check_options(density: float, samples: int, hold: float, seed: int) -> None:
    if not (isinstance(density, (int, float)) and not isinstance(density, bool) and math.isfinite(density)
            and density > 0):
        raise SmrError(f"density must be a positive number, got {density!r}")
    if not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise SmrError(f"samples must be a positive integer, got {samples!r}")
    if not (isinstance(hold, (int, float)) and not isinstance(hold, bool) and math.isfinite(hold) and hold > 0):
        raise SmrError(f"hold must be a positive number of seconds, got {hold!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise SmrError(f"seed must be a non-negative integer, got {seed!r}")
