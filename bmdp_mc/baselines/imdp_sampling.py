"""The incremental MDP (iMDP) baseline of the paper (Huynh, Karaman and Frazzoli, 2012), run directly in
the product of the continuous free space with a co-safe LTL task's DFA.

The loop (:func:`run_imdp`)
---------------------------
Each **round** samples :data:`BATCH` new states uniformly in the free space (rejection sampling in the
bounding box, seeded) and tops the **boundary** samples up to the interior's linear spacing (uniform on
the free-space boundary, ``round(perimeter * sqrt(n / area))`` of them for ``n`` interior samples; the
published algorithm draws one boundary sample per iteration, which near a wall would make almost every
nearest neighbour a boundary sample). Every sampled point ``x`` stands for the product states ``(x, z)``
of all DFA states ``z``. With ``n`` interior samples:

* **Holding time** ``dt_n = HOLD_SCALE * (area * log n / n) ** HOLD_EXPONENT`` seconds: it shrinks more
  slowly than the sample spacing (exponent 1/4 against 1/2, ``theta * varsigma * rho / d_x`` of the
  paper with ``rho = 1/2``, ``d_x = 2``), as local consistency requires.
* **Transitions** of ``(x, z)`` under control ``u``: over the ``k_n = ceil(log n)`` sampled points
  ``x'`` (interior and boundary) nearest the mean ``x + u dt_n``, probabilities proportional to the
  Gaussian density of ``x + u dt_n + sigma W(dt_n)``; the DFA reads the region letter of ``x'``, so the
  successor is ``(x', delta(z, L(x')))``.
* **Terminal values**: 1 at accepting product states (interior ``x'``), 0 at boundary samples (touching
  an obstacle or leaving the bounds fails) and at DFA states that cannot accept any more. A control
  whose mean step, the segment from ``x`` to ``x + u dt_n``, touches the free-space boundary fails
  outright (value 0): its nearest samples would otherwise be whichever interior samples lie near the
  wall between the random boundary samples. Likewise the probability of a successor ``x'`` whose
  segment from ``x`` touches the boundary goes to failure (as a path touching a wall fails in the
  simulator): without it a step past a reflex corner looks safe however close it passes.
* **Bellman update** of a sampled point, for all its live DFA states at once: the candidates are
  ``ceil(log n)`` controls drawn uniformly in the disc ``|u| <= umax``, the :data:`DIRECTIONS` unit
  directions at speed ``umax`` and the point's current control per DFA state (re-evaluated with the
  current holding time); ``J(x, z) = max_u exp(-DISCOUNT_RATE * dt_n) * sum_x' p(x' | x, u) J(x', z')``
  and the maximising control is kept. The discount is the paper's ``alpha ** dt``; a small rate makes
  the maximiser prefer the faster of (nearly) equally safe controls, which plain reachability leaves
  tied where the values round to 1.
* **Asynchronous value iteration**: a new sample starts with the value and controls of the nearest
  existing interior sample; then the round's new samples, and after them the ``K_n = ceil(n **
  UPDATE_EXPONENT)`` interior samples nearest each of them, are updated (in chunks; within a chunk from
  the values before it).

The loop stops at the first of: the sample budget (``samples``; deterministic for a seed, which the tests
use), the density cap ``density * area`` interior samples (the paper: 750 per unit area), or the wall
clock budget ``seconds`` (checked between rounds; the CLI default is :data:`DEFAULT_SECONDS`).

The policy (:class:`ImdpController`)
------------------------------------
The control of a robot at ``x`` with DFA state ``z`` is the iMDP control of the nearest interior sample
in DFA state ``z``. The robot is simulated by the main job's simulator
(:func:`~bmdp_mc.simulation.simulate_closed_loop`: Euler-Maruyama step, failure and time-out rules, the
DFA reading the region the robot actually enters), as for the BMDP and SMR rows.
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

from ..abstraction.build import DEFAULT_DENSITY  # the paper's density: interior samples per unit area here
from ..errors import BmdpError
from ..methods import Context, Row
from ..progress import activity
from ..region_automaton import RegionAutomaton, region_automaton
from ..simulation import MAX_TIME, Geometry, Outcome, simulate_closed_loop
from ..triangulation import Triangulation, triangulate
from ..workspace import Workspace, load_workspace

__all__ = [
    "DEFAULT_SECONDS",
    "BATCH",
    "DIRECTIONS",
    "HOLD_SCALE",
    "HOLD_EXPONENT",
    "UPDATE_EXPONENT",
    "DISCOUNT_RATE",
    "ImdpError",
    "ImdpPolicy",
    "ImdpController",
    "run_imdp",
    "simulate_imdp",
    "main_job_rows",
]

#: Wall-clock budget of one iMDP run, seconds (the paper: four hours).
DEFAULT_SECONDS = 60.0
#: New interior samples per round.
BATCH = 8
#: Fixed candidate controls: unit directions at speed ``umax``, counter-clockwise from east.
DIRECTIONS = 8
#: ``gamma`` of the holding time ``dt_n = gamma * (area * log n / n) ** HOLD_EXPONENT``, s / m^(1/2).
HOLD_SCALE = 0.3
#: Exponent of the holding time in the squared sample spacing ``area * log n / n``.
HOLD_EXPONENT = 0.25
#: ``theta`` of the update set size ``K_n = ceil(n ** theta)``.
UPDATE_EXPONENT = 0.5
#: Discount rate per second of robot time (the value is ``E[exp(-rate * T) 1{accept}]``).
DISCOUNT_RATE = 1e-3
#: Sampled points per Bellman chunk (bounds the memory of one vectorised update).
_CHUNK = 256
#: The pending k-d tree is merged into the main one when it holds more than this share of the points.
_MERGE_SHARE = 0.125


class ImdpError(BmdpError, ValueError):
    """iMDP options that cannot give a run (the message names the culprit)."""


@dataclass(frozen=True, eq=False)
class ImdpPolicy:
    """The outcome of an iMDP run: interior sample ``points`` (n, 2), per point and DFA state the
    ``value`` (n, Z) and ``control`` (n, Z, 2) (NaN at DFA states that stop a run), the number of
    ``boundary`` samples, the simulator's ``automaton``, ``rounds`` done, why the loop ``stopped``
    (``samples``, ``density`` or ``time``) and the wall-clock ``seconds`` spent."""

    spec: str
    workspace: Workspace
    points: np.ndarray
    value: np.ndarray
    control: np.ndarray
    boundary: int
    automaton: RegionAutomaton
    rounds: int
    stopped: str
    seconds: float
    options: dict = field(default_factory=dict)

    @property
    def num_points(self) -> int:
        """Number of interior samples."""
        return len(self.points)

    @property
    def product_states(self) -> int:
        """Number of sampled product states ``(x, z)`` with a live DFA state ``z``."""
        A = self.automaton
        return self.num_points * int(np.count_nonzero(~A.accepting & ~A.rejecting))

    def start_value(self) -> float:
        """The iMDP's (discounted) value at the workspace's start: that of the nearest interior sample
        in the DFA state after reading the start's region."""
        ws, A = self.workspace, self.automaton
        start = np.asarray(ws.start, dtype=float)
        z = int(A.table[A.initial, int(ws.region_of(start[None])[0]) + 1])
        if A.accepting[z]:
            return 1.0
        nearest = int(np.argmin(((self.points - start) ** 2).sum(axis=1)))
        return float(self.value[nearest, z])


class ImdpController:
    """The closed-loop controller of an iMDP policy: the control of the nearest interior sample in the
    run's DFA state (NaN for DFA states without controls)."""

    def __init__(self, policy: ImdpPolicy) -> None:
        self.tree = cKDTree(policy.points)
        self.control = policy.control

    def __call__(self, points: np.ndarray, cells: np.ndarray, states: np.ndarray, time: float) -> np.ndarray:
        """Controls (m, 2) of the runs at ``points`` in DFA ``states``."""
        return self.control[self.tree.query(points)[1], states]


# ---------------------------------------------------------------------------------------- the loop
def run_imdp(
    workspace: Workspace | str,
    spec: str,
    *,
    seconds: float | None = DEFAULT_SECONDS,
    samples: int | None = None,
    density: float = DEFAULT_DENSITY,
    seed: int = 0,
    progress: bool | Callable[[int, float], None] = False,
) -> ImdpPolicy:
    """Run the iMDP loop for the co-safe LTL ``spec`` on a workspace (or its JSON file) until the
    ``samples`` budget of interior samples, the ``density`` cap or ``seconds`` of wall clock (None: no
    such limit), whichever comes first (one round of :data:`BATCH` samples always runs); ``progress``
    is called ``(samples, elapsed seconds)`` after each round (True: a line on stderr)."""
    started = time.perf_counter()
    ws = workspace if isinstance(workspace, Workspace) else load_workspace(workspace)
    _check_options(seconds, samples, density, seed)
    _, automaton = region_automaton(spec, ws.region_names)
    cap = int(math.floor(density * ws.free.area))
    if cap < BATCH:
        raise ImdpError(f"density {density:g} allows fewer than {BATCH} samples on a free area of {ws.free.area:.4g}")
    limit, stopped = (cap, "density") if samples is None or samples >= cap else (samples, "samples")
    if limit < BATCH:
        raise ImdpError(f"samples must be at least {BATCH} (one round), got {samples}")
    report = _progress_line if progress is True else (progress or None)

    chain = _Chain(ws, automaton, np.random.default_rng(seed))
    rounds = 0
    while chain.n < limit:
        if rounds and seconds is not None and time.perf_counter() - started >= seconds:
            stopped = "time"
            break
        chain.round(min(BATCH, limit - chain.n))
        rounds += 1
        if report:
            report(chain.n, time.perf_counter() - started)
    if report is _progress_line:
        sys.stderr.write("\n")
    rows = chain.interior_rows
    live = ~automaton.accepting & ~automaton.rejecting
    control = chain.control[rows]
    control[:, ~live] = np.nan
    options = {"seconds": seconds, "samples": samples, "density": float(density), "seed": int(seed),
               "batch": BATCH, "hold_scale": HOLD_SCALE, "hold_exponent": HOLD_EXPONENT,
               "update_exponent": UPDATE_EXPONENT, "discount_rate": DISCOUNT_RATE}
    return ImdpPolicy(spec, ws, chain.points[rows], chain.value[rows], control, chain.b, automaton,
                      rounds, stopped, time.perf_counter() - started, options)


class _Chain:
    """The growing locally consistent Markov chain of the product: the sampled points (interior and
    boundary, one row each in insertion order), their letters, values (rows, Z) and controls (rows, Z,
    2), and the nearest-neighbour indices of all rows and of the interior rows."""

    def __init__(self, ws: Workspace, automaton: RegionAutomaton, rng: np.random.Generator) -> None:
        self.ws, self.rng = ws, rng
        self.table = automaton.table
        self.accepting = automaton.accepting
        self.live = np.flatnonzero(~automaton.accepting & ~automaton.rejecting)
        self.sigma, self.umax = float(ws.robot.sigma), float(ws.robot.umax)
        self.area = float(ws.free.area)
        self.sampler = _Sampler(ws)
        self.boundary = ws.free.boundary
        shapely.prepare(self.boundary)
        angle = np.arange(DIRECTIONS) * (2 * math.pi / DIRECTIONS)
        self.directions = self.umax * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        Z = automaton.table.shape[0]
        self.n, self.b, self.size = 0, 0, 0  # interior samples, boundary samples, rows
        self.points = np.empty((0, 2))
        self.letter = np.empty(0, dtype=np.int64)
        self.value = np.empty((0, Z))
        self.control = np.empty((0, Z, 2))
        self.interior_rows = np.empty(0, dtype=np.int64)
        self.interior = _Index()
        self.everything = _Index()

    # -------------------------------------------------------------------------------- one round
    def round(self, count: int) -> None:
        """Add ``count`` interior samples (and boundary samples up to the spacing), then update."""
        pts = self.sampler.interior(count, self.rng)
        rows = self._append(pts, self.ws.region_of(pts) + 1)
        if self.n:
            near = self.interior.query(pts, 1)[1][:, 0]
            self.value[rows] = self.value[near]
            self.control[rows] = self.control[near]
        self.value[np.ix_(rows, np.flatnonzero(self.accepting))] = 1.0
        self.n += count
        self.interior_rows = np.concatenate([self.interior_rows, rows])
        self.interior.add(pts, rows)
        self.everything.add(pts, rows)
        want = int(round(self.sampler.perimeter * math.sqrt(self.n / self.area)))
        if want > self.b:  # boundary rows keep value 0 and no control
            bpts = self.sampler.boundary(want - self.b, self.rng)
            self.everything.add(bpts, self._append(bpts, np.zeros(len(bpts), dtype=np.int64)))
            self.b = want
        K = min(self.n, int(math.ceil(self.n ** UPDATE_EXPONENT)))
        others = np.setdiff1d(self.interior.query(pts, K)[1], rows)
        for group in (rows, others):
            for lo in range(0, len(group), _CHUNK):
                self._update(group[lo:lo + _CHUNK])

    def _append(self, pts: np.ndarray, letters: np.ndarray) -> np.ndarray:
        """Append rows for ``pts`` (value 0, no control) and return their indices."""
        start, end = self.size, self.size + len(pts)
        if end > len(self.points):
            cap = max(end, 2 * len(self.points), 256)
            for name, fill in (("points", 0.0), ("letter", 0), ("value", 0.0), ("control", np.nan)):
                old = getattr(self, name)
                new = np.full((cap,) + old.shape[1:], fill, dtype=old.dtype)
                new[:len(old)] = old
                setattr(self, name, new)
        self.points[start:end] = pts
        self.letter[start:end] = letters
        self.size = end
        return np.arange(start, end)

    # -------------------------------------------------------------------------------- Bellman
    def hold(self) -> float:
        """The holding time ``dt_n`` of the current interior sample count."""
        n = max(self.n, 2)
        return HOLD_SCALE * (self.area * math.log(n) / n) ** HOLD_EXPONENT

    def transitions(self, x: np.ndarray, u: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Successor rows and probabilities (m, c, k) of the chain from the (m, 2) points ``x`` under
        the (m, c, 2) controls ``u`` held for ``tau``: the ``k_n`` samples nearest the mean, weighted by
        the Gaussian density of the end point. The mass of a successor whose segment from ``x`` touches
        the free-space boundary is removed (that share of the transition fails), and all of it where
        the segment from ``x`` to the mean does."""
        m, c = u.shape[:2]
        k = min(self.size, int(math.ceil(math.log(max(self.n, 2)))))
        mean = (x[:, None, :] + tau * u).reshape(-1, 2)
        dist, nb = self.everything.query(mean, k)
        d2 = dist ** 2
        w = np.exp(-(d2 - d2[:, :1]) / (2 * self.sigma ** 2 * tau))
        w /= w.sum(axis=1, keepdims=True)
        clearance = np.repeat(shapely.distance(self.boundary, shapely.points(x)), c)
        start = np.repeat(x, c, axis=0)
        # only a segment at least as long as the clearance of its start can reach the boundary
        near = np.flatnonzero(clearance <= np.sqrt(((mean - start) ** 2).sum(axis=1)))
        if near.size:
            lines = shapely.linestrings(np.stack([start[near], mean[near]], axis=1))
            w[near[shapely.intersects(self.boundary, lines)]] = 0.0
        ends = self.points[nb]  # (m c, k, 2)
        qi, j = np.nonzero(clearance[:, None] <= np.sqrt(((ends - start[:, None, :]) ** 2).sum(axis=2)))
        if qi.size:
            lines = shapely.linestrings(np.stack([start[qi], ends[qi, j]], axis=1))
            hit = shapely.intersects(self.boundary, lines)
            w[qi[hit], j[hit]] = 0.0
        return nb.reshape(m, c, k), w.reshape(m, c, k)

    def _update(self, rows: np.ndarray) -> None:
        """Bellman update of the interior rows ``rows`` in all live DFA states."""
        m, live, L = len(rows), self.live, len(self.live)
        if not m or not L:
            return
        tau = self.hold()
        C = int(math.ceil(math.log(max(self.n, 2))))
        radius = self.umax * np.sqrt(self.rng.random((m, C)))
        angle = self.rng.random((m, C)) * (2 * math.pi)
        shared = np.concatenate([np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1),
                                 np.broadcast_to(self.directions, (m, DIRECTIONS, 2))], axis=1)  # (m, S, 2)
        own = self.control[rows][:, live]  # (m, L, 2): the current control per live DFA state
        has = np.isfinite(own).all(axis=-1)
        cand = np.concatenate([shared, np.where(has[..., None], own, 0.0)], axis=1)  # (m, S + L, 2)
        S = shared.shape[1]
        nb, w = self.transitions(self.points[rows], cand, tau)  # (m, S + L, k)
        letters = self.letter[nb]
        alpha = math.exp(-DISCOUNT_RATE * tau)
        # shared candidates in every live DFA state: (L, m, S)
        val = self.value[nb[None, :, :S], self.table[live][:, letters[:, :S]]]
        q = alpha * np.einsum("lmsk,msk->lms", val, w[:, :S])
        # the current control of DFA state live[l], in that state only: (L, m)
        z_own = self.table[live[None, :, None], letters[:, S:]]  # (m, L, k)
        q_own = alpha * (self.value[nb[:, S:], z_own] * w[:, S:]).sum(axis=2)
        q_own = np.where(has, q_own, -np.inf).T
        best = np.argmax(q, axis=2)  # (L, m)
        q_best = np.take_along_axis(q, best[..., None], axis=2)[..., 0]
        keep = q_own >= q_best  # ties keep the current control
        value = np.where(keep, q_own, q_best)
        pick = cand[np.arange(m)[None, :], np.where(keep, S + np.arange(L)[:, None], best)]  # (L, m, 2)
        self.value[rows[:, None], live[None, :]] = value.T
        self.control[rows[:, None], live[None, :]] = pick.transpose(1, 0, 2)


class _Index:
    """Nearest neighbours in a growing point set: a main k-d tree and a tree of the points added since
    it was built (rebuilt on every :meth:`add`, merged into the main one beyond :data:`_MERGE_SHARE`)."""

    def __init__(self) -> None:
        self.points = np.empty((0, 2))
        self.ids = np.empty(0, dtype=np.int64)
        self.main: cKDTree | None = None
        self.main_size = 0
        self.pending: cKDTree | None = None

    def add(self, points: np.ndarray, ids: np.ndarray) -> None:
        """Insert ``points`` under the given ``ids``."""
        self.points = np.concatenate([self.points, points])
        self.ids = np.concatenate([self.ids, ids])
        if len(self.points) - self.main_size > _MERGE_SHARE * self.main_size:
            self.main, self.main_size, self.pending = cKDTree(self.points), len(self.points), None
        else:
            self.pending = cKDTree(self.points[self.main_size:])

    def query(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances and ids (q, k), nearest first, of the ``k`` points nearest each query."""
        parts = []
        for tree, offset in ((self.main, 0), (self.pending, self.main_size)):
            if tree is not None:
                kk = min(k, tree.n)
                d, i = tree.query(queries, kk)
                parts.append((d.reshape(len(queries), kk), i.reshape(len(queries), kk) + offset))
        d = np.concatenate([p[0] for p in parts], axis=1)
        i = np.concatenate([p[1] for p in parts], axis=1)
        if len(parts) > 1:
            order = np.argsort(d, axis=1, kind="stable")[:, :k]
            d, i = np.take_along_axis(d, order, axis=1), np.take_along_axis(i, order, axis=1)
        return d, self.ids[i]


class _Sampler:
    """Uniform samples in the free space (rejection in the bounding box) and on its boundary."""

    def __init__(self, ws: Workspace) -> None:
        self.ws = ws
        self.box = ws.free.bounds
        x0, y0, x1, y1 = self.box
        self.fraction = ws.free.area / ((x1 - x0) * (y1 - y0))
        rings = [np.asarray(r.coords) for r in shapely.get_parts(shapely.get_rings(ws.free))]
        a, b = np.concatenate([r[:-1] for r in rings]), np.concatenate([r[1:] for r in rings])
        lengths = np.sqrt(((b - a) ** 2).sum(axis=1))
        keep = lengths > 0
        self.seg_a, self.seg_b, self.lengths = a[keep], b[keep], lengths[keep]
        self.cum = np.cumsum(self.lengths)
        self.perimeter = float(self.cum[-1])

    def interior(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` points uniform in the interior of the free space."""
        x0, y0, x1, y1 = self.box
        chunks, have = [], 0
        while have < count:
            p = rng.uniform((x0, y0), (x1, y1), size=(int((count - have) / self.fraction * 1.2) + 4, 2))
            p = p[self.ws.in_free(p)]
            chunks.append(p)
            have += len(p)
        return np.concatenate(chunks)[:count]

    def boundary(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` points uniform (by length) on the free-space boundary."""
        s = rng.random(count) * self.perimeter
        j = np.minimum(np.searchsorted(self.cum, s, side="right"), len(self.cum) - 1)
        t = (s - (self.cum[j] - self.lengths[j])) / self.lengths[j]
        return self.seg_a[j] + np.clip(t, 0.0, 1.0)[:, None] * (self.seg_b[j] - self.seg_a[j])


# ---------------------------------------------------------------------------------------- simulation
def simulate_imdp(
    policy: ImdpPolicy,
    *,
    triangulation: Triangulation | None = None,
    runs: int = 1000,
    seed: int | None = 0,
    max_time: float = MAX_TIME,
    record: int = 0,
) -> Outcome:
    """Closed-loop runs of the continuous robot under the iMDP policy from the workspace's start, with
    the main job's simulator (robot time cap ``max_time`` s); ``triangulation`` (default: the
    workspace's) tracks the robot."""
    ws = policy.workspace
    geometry = Geometry(ws, triangulation if triangulation is not None else triangulate(ws))
    return simulate_closed_loop(geometry, ImdpController(policy), policy.automaton, ws.start,
                                runs=runs, seed=seed, max_time=max_time, record=record)


def main_job_rows(context: Context, specs: Mapping[str, str]) -> list[Row]:
    """The main job's ``imdp`` rows (``bmdp-mc run --with-imdp``): per named spec one iMDP run of
    ``context.options["imdp_seconds"]`` (default :data:`DEFAULT_SECONDS`) wall-clock seconds, or until
    the job's density, then ``context.runs`` simulated runs. ``abstraction_seconds`` is None (iMDP
    builds no reusable abstraction), ``policy_seconds`` the time spent, ``lower`` and ``upper`` None (no
    bounds); the extra fields hold the samples, the (discounted) value at the start and why it stopped."""
    ws = context.workspace
    seconds = float(context.options.get("imdp_seconds", DEFAULT_SECONDS))
    tri = triangulate(ws)
    rows = []
    for name, spec in specs.items():
        context.log(f"imdp {name}: sampling for up to {seconds:g} s or density {context.density:g}")
        with activity(f"imdp {name} sampling", expected=seconds):  # the time budget: a true ETA
            policy = run_imdp(ws, spec, seconds=seconds, density=context.density, seed=context.seed)
        context.log(f"imdp {name}: {policy.num_points} samples ({policy.boundary} on the boundary) in "
                    f"{policy.seconds:.2f} s, stopped by {policy.stopped}; value {policy.start_value():.6g}")
        with activity(f"imdp {name} simulate {context.runs} runs"):
            summary = simulate_imdp(policy, triangulation=tri, runs=context.runs, seed=context.seed).summary()
        context.log(f"imdp {name}: success {summary['successes']}/{summary['runs']}, failures {summary['failures']}")
        rows.append(Row(
            method="imdp", spec=name, abstraction_seconds=None, policy_seconds=policy.seconds,
            success_rate=summary["success_rate"], lower=None, upper=None,
            extra={"formula": spec, "ci95": summary["ci95"], "failures": summary["failures"],
                   "mean_time": summary["mean_time"], "runs": summary["runs"], "states": policy.num_points,
                   "boundary_states": policy.boundary, "product_states": policy.product_states,
                   "rounds": policy.rounds, "stopped": policy.stopped, "value": policy.start_value(),
                   "budget_seconds": seconds},
        ))
    return rows


def _check_options(seconds: float | None, samples: int | None, density: float, seed: int) -> None:
    if seconds is not None and not (isinstance(seconds, (int, float)) and not isinstance(seconds, bool)
                                    and math.isfinite(seconds) and seconds > 0):
        raise ImdpError(f"seconds must be a positive number, got {seconds!r}")
    if samples is not None and not (isinstance(samples, int) and not isinstance(samples, bool) and samples >= 1):
        raise ImdpError(f"samples must be a positive integer, got {samples!r}")
    if not (isinstance(density, (int, float)) and not isinstance(density, bool) and math.isfinite(density)
            and density > 0):
        raise ImdpError(f"density must be a positive number, got {density!r}")
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise ImdpError(f"seed must be a non-negative integer, got {seed!r}")


def _progress_line(samples: int, elapsed: float) -> None:
    sys.stderr.write(f"\rimdp: {samples} samples, {elapsed:.1f} s")
    sys.stderr.flush()
