"""The stochastic motion roadmap (SMR) baseline of the paper: a sampled point MDP of the robot, its
product with a co-safe LTL task's DFA, the maximal-probability policy and its closed-loop simulation.

Roadmap (:func:`build_roadmap`)
-------------------------------
* **States**: ``round(density * area)`` points drawn uniformly in the free space (rejection sampling in
  the bounding box, seeded), numbered in a row-band order for locality; plus one absorbing
  ``failure`` state (index ``n``).
* **Controls**: :data:`DIRECTIONS` unit directions (E, NE, N, ..., SE) at speed ``umax``, each held for
  ``hold`` = 100 ms.
* **Transitions**: ``samples`` Monte Carlo runs of ``dx = u dt + sigma dW`` per (state, control). The
  end point goes to its nearest sampled state (scipy's cKDTree), or to ``failure`` when the path touched
  an obstacle or left the bounds. Paths are checked in sub-steps of the simulator's step
  :data:`~bmdp_mc.simulation.DT` (5 ms, 20 per hold), each sub-segment tested against the free-space
  boundary (touching counts, as in the simulator). A path all of whose sub-step points stay closer to its
  start than the start's distance to the boundary cannot touch it and is not tested. States farther
  than ``umax * hold + TAIL * sigma * sqrt(hold)`` from the boundary are not sub-stepped: their end
  point is drawn exactly (Gaussian); the probability that a path from there touches the boundary is
  below ``4 exp(-TAIL**2 / 4)`` < 1e-15 (the reflection bound for the Brownian part).
* **Model**: a point MDP in the :class:`~bmdp_mc.imdp.IMDP` class, ``lower == upper`` = the empirical
  frequencies (duplicate end states merged); labels: each region's name on the sampled states inside it
  (:meth:`Workspace.region_of`), and ``failure``. Results are reproducible for a given ``seed`` (every
  batch of :data:`BATCH` states draws from its own stream).

Policy (:func:`plan_smr`) and simulation (:func:`simulate_smr`)
---------------------------------------------------------------
The product with the spec's DFA (:func:`~bmdp_mc.product.build_product`, the roadmap's initial state is
the sampled state nearest the start) solved for maximal reachability of acceptance by the native solver;
the SMR's value at the start is that of the initial product state (lower == upper).

The continuous robot is simulated by the main job's simulator
(:func:`~bmdp_mc.simulation.simulate_closed_loop`, same Euler-Maruyama step, failure and time-out
rules) with the same DFA rule as the BMDP runs: the DFA reads the region the robot actually enters
(the triangulation conforms to the regions), so success means the same for every method. The control
at the start of each 100 ms hold (the roadmap's ``hold``; the simulator keeps it for the whole period) is
the SMR action of the nearest sampled state ``s`` for which the product state ``(s, z)`` with the run's
current DFA state ``z`` exists and is not absorbing (almost always simply the nearest sampled state; the
exception is a robot within half a sample spacing of a region's edge whose nearest sample lies on the
other side).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ..abstraction.build import DEFAULT_DENSITY
from ..errors import BmdpError, PropertyError
from ..progress import activity, progress_bar
from ..imdp import IMDP
from ..ltl import to_dfa
from ..mainjob import Context, Row
from ..planning import letter_valuations
from ..product import Product, _dead_states, build_product
from ..simulation import DT, Automaton, Geometry, Outcome, simulate_closed_loop
from ..solvers.ivi import solve_reachability
from ..triangulation import Triangulation, triangulate
from ..workspace import Workspace, load_workspace

__all__ = [
    "DEFAULT_DENSITY",
    "DEFAULT_SAMPLES",
    "HOLD",
    "DIRECTIONS",
    "BATCH",
    "TAIL",
    "SmrError",
    "Roadmap",
    "SmrPlan",
    "SmrController",
    "build_roadmap",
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
#: States farther than ``umax * hold + TAIL * sigma * sqrt(hold)`` from the boundary are not sub-stepped.
TAIL = 12.0
_FAILURE_ACTION = "stay"


class SmrError(BmdpError, ValueError):
    """Roadmap options that cannot give an SMR (the message names the culprit)."""


@dataclass(frozen=True, eq=False)
class Roadmap:
    """A stochastic motion roadmap: ``points`` (n, 2) sampled states, their ``region`` index (-1: none),
    and the point MDP ``mdp`` over states ``0..n-1`` plus ``failure`` = n; ``seconds``: build time."""

    workspace: Workspace
    points: np.ndarray
    region: np.ndarray
    mdp: IMDP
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


# ---------------------------------------------------------------------------------------- roadmap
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
    points = _sample_free(ws, count, np.random.default_rng([seed, 0]))
    n, k = len(points), len(DIRECTIONS)
    tree = cKDTree(points)
    dynamics = _Dynamics(ws, hold, samples)
    distance = shapely.distance(dynamics.boundary, shapely.points(points))
    total = -(-n // BATCH)
    keys, counts = [], []
    for b, lo in enumerate(range(0, n, BATCH)):
        end, failed = dynamics.end_points(points[lo:lo + BATCH], distance[lo:lo + BATCH],
                                          np.random.default_rng([seed, 1, b]))
        succ = np.full(failed.shape, n, dtype=np.int64)
        succ[~failed] = tree.query(end[~failed], workers=workers)[1]
        choice = lo * k + np.arange(failed.size) // samples  # global (state, control) index of each run
        key, c = np.unique(choice * (n + 1) + succ, return_counts=True)
        keys.append(key)
        counts.append(c)
        if report:
            report(b + 1, total)
    key, c = np.concatenate(keys), np.concatenate(counts)
    region = ws.region_of(points)
    start = int(tree.query(np.asarray(ws.start, dtype=float))[1])
    mdp = _assemble(n, key // (n + 1), key % (n + 1), c / samples, region, ws.region_names, start)
    options = {"density": float(density), "samples": int(samples), "hold": float(hold), "seed": int(seed),
               "substeps": dynamics.substeps}
    return Roadmap(ws, points, region, mdp, options, time.perf_counter() - started)


def _assemble(n: int, choice: np.ndarray, succ: np.ndarray, prob: np.ndarray, region: np.ndarray,
              names: list[str], initial: int) -> IMDP:
    """The point MDP: ``k`` choices per sampled state from the sorted (choice, successor, probability)
    branches, one ``stay`` self-loop at the failure state ``n``."""
    k = len(DIRECTIONS)
    m = n * k
    per_choice = np.bincount(choice, minlength=m)
    branch_offsets = np.concatenate([[0], np.cumsum(per_choice), [len(succ) + 1]])
    labels = {name: np.append(region == i, False) for i, name in enumerate(names)}
    labels["failure"] = np.arange(n + 1) == n
    return IMDP(
        choice_offsets=np.append(np.arange(0, m + 1, k), m + 1),
        branch_offsets=branch_offsets,
        successors=np.append(succ, n),
        lower=np.append(prob, 1.0),
        upper=np.append(prob, 1.0),
        action_names=DIRECTIONS + (_FAILURE_ACTION,),
        choice_actions=np.append(np.tile(np.arange(k), n), k),
        labels=labels,
        initial=initial,
    )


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


class _Dynamics:
    """Monte Carlo of ``dx = u dt + sigma dW`` over one hold, for the roadmap's controls."""

    def __init__(self, ws: Workspace, hold: float, samples: int) -> None:
        self.sigma, self.umax, self.hold, self.samples = float(ws.robot.sigma), float(ws.robot.umax), hold, samples
        self.substeps = max(1, int(math.ceil(hold / DT - 1e-9)))
        self.controls = _controls(self.umax)
        self.boundary = ws.free.boundary
        shapely.prepare(self.boundary)
        self.safe = self.umax * hold + TAIL * self.sigma * math.sqrt(hold)

    def end_points(self, x0: np.ndarray, distance: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """End points (B * k * samples, 2) in (state, control, sample) order and whether each path
        touched the free-space boundary."""
        B, k, m = len(x0), len(self.controls), self.samples
        drift = np.broadcast_to(self.controls[None, :, None, :] * self.hold, (B, k, m, 2))
        end = x0[:, None, None, :] + drift + self.sigma * math.sqrt(self.hold) * rng.standard_normal((B, k, m, 2))
        failed = np.zeros((B, k, m), dtype=bool)
        near = np.flatnonzero(distance <= self.safe)
        if near.size:
            path = self._paths(x0[near], rng)  # (b, k, m, K, 2)
            end[near] = path[..., -1, :]
            failed[near] = self._touches(x0[near], distance[near], path)
        return end.reshape(-1, 2), failed.reshape(-1)

    def _paths(self, x0: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sub-step points of ``samples`` paths per control from each start (start not included)."""
        B, k, m, K = len(x0), len(self.controls), self.samples, self.substeps
        dt = self.hold / K
        steps = self.sigma * math.sqrt(dt) * rng.standard_normal((B, k, m, K, 2))
        steps += (self.controls * dt)[None, :, None, None, :]
        return x0[:, None, None, None, :] + np.cumsum(steps, axis=3)

    def _touches(self, x0: np.ndarray, distance: np.ndarray, path: np.ndarray) -> np.ndarray:
        """(b, k, m) whether each sub-stepped path touches the boundary (touching counts)."""
        B, k, m, K, _ = path.shape
        reach = np.sqrt(((path - x0[:, None, None, None, :]) ** 2).sum(axis=-1)).max(axis=-1)
        maybe = np.flatnonzero(reach.reshape(-1) >= np.repeat(distance, k * m))
        out = np.zeros(B * k * m, dtype=bool)
        if maybe.size:
            starts = np.repeat(x0, k * m, axis=0)[maybe]
            lines = np.concatenate([starts[:, None, :], path.reshape(-1, K, 2)[maybe]], axis=1)
            out[maybe] = shapely.intersects(self.boundary, shapely.linestrings(lines))
        return out.reshape(B, k, m)


# ---------------------------------------------------------------------------------------- policy
@dataclass(frozen=True, eq=False)
class SmrPlan:
    """The SMR policy of a spec: the product, its maximal acceptance probabilities ``values``, the
    chosen ``action[s, z]`` (index into :data:`DIRECTIONS`, -1 where (s, z) was not built or is
    absorbing), the simulator's automaton over region letters, and ``seconds`` {dfa, product, solve}."""

    spec: str
    roadmap: Roadmap
    product: Product
    values: np.ndarray
    action: np.ndarray
    automaton: Automaton
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def value(self) -> float:
        """The SMR's probability of acceptance at the start (the initial product state)."""
        return float(self.values[self.product.initial])

    @property
    def policy_seconds(self) -> float:
        """dfa + product + solve, as for the BMDP policies."""
        return self.seconds["dfa"] + self.seconds["product"] + self.seconds["solve"]


def plan_smr(roadmap: Roadmap, spec: str) -> SmrPlan:
    """The maximal-probability SMR policy of the co-safe LTL ``spec`` over the workspace's regions."""
    t0 = time.perf_counter()
    names = tuple(roadmap.workspace.region_names)
    dfa = to_dfa(spec)
    unknown = [p for p in dfa.propositions if p not in names]
    if unknown:
        raise PropertyError(
            f"spec uses atom {unknown[0]!r} which names no region; the regions are: {', '.join(names) or 'none'}"
        )
    t1 = time.perf_counter()
    product = build_product(roadmap.mdp, dfa)
    t2 = time.perf_counter()
    solution = solve_reachability(product.imdp, product.accepting)
    t3 = time.perf_counter()
    Z = int(dfa.num_states)
    action = np.full((roadmap.num_points, Z), -1, dtype=np.int8)
    live = ~product.absorbing & (product.model_state < roadmap.num_points)
    action[product.model_state[live], product.dfa_state[live]] = solution.policy[live]
    table = np.asarray(dfa.table(letter_valuations(names, dfa.propositions)), dtype=np.int64)
    accepting = np.zeros(Z, dtype=bool)
    accepting[sorted(dfa.accepting)] = True
    automaton = Automaton(table, int(dfa.initial), accepting, _dead_states(table, accepting))
    seconds = {"dfa": t1 - t0, "product": t2 - t1, "solve": t3 - t2}
    return SmrPlan(spec, roadmap, product, solution.values, action, automaton, seconds)


class SmrController:
    """The closed-loop controller of an SMR policy (see the module docstring): per DFA state, the
    action of the nearest sampled state that has one."""

    def __init__(self, plan: SmrPlan) -> None:
        points, action = plan.roadmap.points, plan.action
        self.controls = _controls(float(plan.roadmap.workspace.robot.umax))
        self.trees: dict[int, tuple[cKDTree, np.ndarray]] = {}
        for z in range(action.shape[1]):
            has = np.flatnonzero(action[:, z] >= 0)
            if has.size:
                self.trees[z] = (cKDTree(points[has]), action[has, z].astype(np.int64))

    def __call__(self, points: np.ndarray, cells: np.ndarray, states: np.ndarray, time: float) -> np.ndarray:
        """Controls (m, 2) of the runs at ``points`` in DFA ``states``; NaN where a DFA state has no action."""
        out = np.full(points.shape, np.nan)
        for z in np.unique(states):
            if int(z) in self.trees:
                tree, act = self.trees[int(z)]
                rows = np.flatnonzero(states == z)
                out[rows] = self.controls[act[tree.query(points[rows])[1]]]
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
    per named spec its policy and ``context.runs`` simulated runs. ``abstraction_seconds``: the roadmap
    build; ``policy_seconds``: dfa + product + solve; ``lower == upper``: the SMR's value at the start."""
    ws = context.workspace
    context.log(f"smr: building the roadmap of {ws.name} at density {context.density:g}")
    roadmap = build_roadmap(ws, density=context.density, seed=context.seed, jobs=context.jobs,
                            progress=sys.stderr.isatty())
    context.log(f"smr: {roadmap.num_points} states, {roadmap.mdp.num_transitions} transitions "
                f"in {roadmap.seconds:.2f} s")
    tri = triangulate(ws, triangles=context.triangles)  # the abstraction's: the same robot tracking
    rows = []
    for name, spec in specs.items():
        with activity(f"smr {name} plan"):
            plan = plan_smr(roadmap, spec)
        context.log(f"smr {name}: planned in {plan.policy_seconds:.2f} s, {plan.product.num_states} product "
                    f"states, value {plan.value:.6g}")
        with activity(f"smr {name} simulate {context.runs} runs"):
            summary = simulate_smr(plan, triangulation=tri, runs=context.runs, seed=context.seed).summary()
        context.log(f"smr {name}: success {summary['successes']}/{summary['runs']}, failures {summary['failures']}")
        rows.append(Row(
            method="smr", spec=name, abstraction_seconds=roadmap.seconds, policy_seconds=plan.policy_seconds,
            success_rate=summary["success_rate"], lower=plan.value, upper=plan.value,
            extra={"formula": spec, "ci95": summary["ci95"], "failures": summary["failures"],
                   "mean_time": summary["mean_time"], "runs": summary["runs"], "states": roadmap.num_points,
                   "transitions": roadmap.mdp.num_transitions, "samples": roadmap.options["samples"],
                   "policy_seconds_parts": dict(plan.seconds), "product_states": int(plan.product.num_states)},
        ))
    return rows


def _controls(umax: float) -> np.ndarray:
    """(8, 2) velocities of :data:`DIRECTIONS` at speed ``umax``."""
    angle = np.arange(len(DIRECTIONS)) * (math.pi / 4)
    return umax * np.stack([np.cos(angle), np.sin(angle)], axis=1)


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
