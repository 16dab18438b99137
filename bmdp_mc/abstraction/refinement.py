"""Refinement: split the entry segments whose intervals cost the range at the start most, recompute the
triangles whose states changed, re-plan, and repeat until the range closes.

**What is split.** An entry state ``(q, e, s)`` is a segment of the entry line of edge ``e``; both
triangles of an edge number the same segments, so a split adds one boundary to the edge, on both sides
(its middle; for an end segment, the middle of the part between the edge's end point and its inner
boundary). Segments shorter than :data:`MIN_SEGMENT` fine spacings on either side of the new boundary
are not split: the landing chain does not resolve them. The start state is refined by halving the
radius around the start point of the chain nodes behind its intervals (down to
:data:`~.entry.MIN_START_RADIUS`).

**Which.** The sensitivity of the start value to a state's intervals: under the pessimistic policy
and nature's minimising choice (the chain that attains the lower bound), the expected number of visits
of each product state (discounted by :data:`DISCOUNT` per step) times how much nature's freedom there
costs, ``max p.L - min p.L`` over the state's interval polytope (``L`` the lower values); likewise for
the optimistic policy and the upper values. A state's score sums over its product copies and over its
mirror on the other side of its edge.

**What is recomputed.** The landing distributions of the triangles on either side of a split edge (all
their actions; the controllers are kept) and of the start triangle when its radius shrinks: the
refined states' own intervals and those of the states that can land in them. Every other state keeps
its intervals, renumbered. The result is bitwise the abstraction that recomputing every triangle with
the new segments would give.

**Monotone.** The pieces of a split segment range over subsets of its samples, so their own intervals
are nested in its; but the lower bounds of landing in the two pieces need not sum to the lower bound of
landing in the segment (an exit whose window straddles the new boundary is sure for neither piece), so
a round can, rarely, lower the start's lower bound. Such a round is undone and its segments are not
tried again: the rounds' lower bounds never decrease and their upper bounds never increase.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np
from scipy.sparse import csr_matrix

from ..numerics import one_blas_thread
from ..parallel import parallel_map
from .build import entry_states, triangle_geometry, triangle_intervals
from .entry import FACTOR, MIN_START_RADIUS
from .intervals import Rows, assemble_imdp
from .model import Abstraction, EntryStates

__all__ = ["MIN_SEGMENT", "PER_ROUND", "Round", "refine", "refine_rounds", "split_scores", "split"]

#: Shortest piece a split may leave, in fine spacings (``h / FACTOR``).
MIN_SEGMENT = 1.0
#: States refined per round (at most).
PER_ROUND = 64
#: Discount per abstract step of the expected visits behind the scores.
DISCOUNT = 0.999
#: The visits sum at most this many steps, and stops once the remaining discounted mass is below
#: ``VISITS_TAIL`` (a heuristic's accuracy: the scores only rank the states).
VISITS_STEPS = 5000
VISITS_TAIL = 1e-6
#: Triangles per task of the parallel recomputation.
TASK = 8


@dataclass(frozen=True)
class Round:
    """One round of refinement: ``round`` (0: the input), IMDP ``states`` and ``transitions``,
    segment ``splits`` made in it, the start state's ``start_radius`` (lattice spacings), its ``seconds``
    and the ``total_seconds`` so far (wall time), the same as processor time (``cpu_seconds``,
    ``total_cpu_seconds``: this process and its finished worker processes), the pessimistic policy's
    lower bound ``lower`` and the optimistic policy's upper bound ``upper`` at the start, ``gap`` their
    difference, and ``undone`` (states whose refinement would have lowered the lower bound or raised
    the upper bound, undone first)."""

    round: int
    states: int
    transitions: int
    splits: int
    start_radius: float
    seconds: float
    total_seconds: float
    lower: float
    upper: float
    gap: float
    undone: int
    cpu_seconds: float
    total_cpu_seconds: float

    def to_json(self) -> dict[str, Any]:
        """The row as a JSON object."""
        return dataclasses.asdict(self)


def refine(abstraction: Abstraction, spec: str, *, until_gap: float | None = None, budget: float | None = None,
           per_round: int = PER_ROUND, jobs: int | None = None) -> Abstraction:
    """The abstraction after refining for the co-safe LTL ``spec`` until the range at the start is at
    most ``until_gap`` wide, ``budget`` seconds have passed, or nothing is left to split (see
    :func:`refine_rounds`)."""
    last = abstraction
    for last, _, _ in refine_rounds(abstraction, spec, until_gap=until_gap, budget=budget, per_round=per_round,
                                    jobs=jobs):
        pass
    return last


def refine_rounds(abstraction: Abstraction, spec: str, *, until_gap: float | None = None,
                  budget: float | None = None, per_round: int = PER_ROUND, jobs: int | None = None,
                  plan_options: dict | None = None) -> Iterator[tuple[Abstraction, Any, Round]]:
    """Yield (abstraction, plan, :class:`Round`) for the input (round 0) and after each round that
    split something. The plans hold the two ends refinement reads, the pessimistic policy's lower and
    the optimistic policy's upper values (:func:`~bmdp_mc.planning.plan` without ``evaluate``, unless
    ``plan_options`` say otherwise).

    Stops before a round once the gap is at most ``until_gap`` or ``budget`` seconds have been spent
    (a budget of 0: only round 0, the input unchanged; the times count the refinement itself, not the
    caller's work between rounds), and when no state is left to split. ``per_round``: states split per
    round; ``jobs``: processes for the recomputation (default: all cores)."""
    from ..planning import plan

    if until_gap is not None and not (math.isfinite(until_gap) and until_gap >= 0):
        raise ValueError(f"until_gap must be a number >= 0, got {until_gap!r}")
    if budget is not None and not (math.isfinite(budget) and budget >= 0):
        raise ValueError(f"budget must be a number of seconds >= 0, got {budget!r}")
    if per_round < 1:
        raise ValueError(f"per_round must be at least 1, got {per_round!r}")
    options = {"evaluate": False, **(plan_options or {})}
    spent = cpu = 0.0  # wall and processor seconds inside this generator (not the caller's between rounds)
    resumed, used = time.perf_counter(), _cpu()
    A = abstraction
    P = plan(A, spec, **options)
    lower, upper = P.pessimistic["lower"], P.optimistic["upper"]
    spent, cpu = time.perf_counter() - resumed, _cpu() - used
    yield A, P, Round(0, A.imdp.num_states, A.imdp.num_transitions, 0, A.start_radius, spent, spent, lower, upper,
                      upper - lower, 0, cpu, cpu)
    tried: set[tuple] = set()
    number = 0
    while True:
        resumed, used = time.perf_counter(), _cpu()
        if until_gap is not None and upper - lower <= until_gap:
            return
        undone, scores = 0, split_scores(P)  # the same for every try on this plan
        while True:
            if budget is not None and spent + time.perf_counter() - resumed >= budget:
                return
            chosen = _candidates(A, scores, tried, per_round)
            if not len(chosen):
                return
            tried.update(_identity(A, int(s)) for s in chosen)
            B = split(A, chosen, jobs=jobs)
            Q = plan(B, spec, **options)
            lo, hi = Q.pessimistic["lower"], Q.optimistic["upper"]
            if lo >= lower and hi <= upper:
                break
            undone += len(chosen)
        number += 1
        splits = int(np.count_nonzero(chosen != A.start_state))
        A, P, lower, upper = B, Q, lo, hi
        seconds, cpu_seconds = time.perf_counter() - resumed, _cpu() - used
        spent += seconds
        cpu += cpu_seconds
        yield A, P, Round(number, A.imdp.num_states, A.imdp.num_transitions, splits, A.start_radius, seconds, spent,
                          lower, upper, upper - lower, undone, cpu_seconds, cpu)


def _cpu() -> float:
    """Processor seconds of this process and of its finished child processes."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


# ------------------------------------------------------------------------------------------ scores
def split_scores(plan: Any) -> np.ndarray:
    """(S + 1,) sensitivity of the range at the start of ``plan`` (a :class:`~bmdp_mc.planning.Plan`)
    to the intervals of each entry state and its mirror, and of the start state (see the module
    docstring)."""
    from ..planning import restrict

    A, product = plan.abstraction, plan.product
    total = np.zeros(product.num_states)
    for which, minimise in (("pessimistic", True), ("optimistic", False)):
        r = plan.hybrid.policy(which)
        values = r.lower if minimise else r.upper
        chain = restrict(product.imdp, np.maximum(r.choice, 0))
        worst = _extreme(chain, values, lowest_first=minimise)
        best = _extreme(chain, values, lowest_first=not minimise)
        cost = np.abs(np.add.reduceat((best - worst) * values[chain.successors], chain.branch_offsets[:-1]))
        total += _visits(chain, worst, int(product.initial)) * cost
    per_state = np.bincount(product.model_state, weights=total, minlength=A.imdp.num_states)[: A.start_state + 1]
    per_state[: A.start_state] += per_state[_mirrors(A)]
    return per_state


def _extreme(chain, values: np.ndarray, *, lowest_first: bool) -> np.ndarray:
    """Per branch of the interval chain ``chain`` (one choice per state), nature's distribution that
    puts the most mass on the lowest (``lowest_first``) or highest successor values."""
    owner = np.repeat(np.arange(chain.num_states), np.diff(chain.branch_offsets))
    key = values[chain.successors]
    order = np.lexsort((key if lowest_first else -key, owner))
    lo, width = chain.lower[order], (chain.upper - chain.lower)[order]
    starts = chain.branch_offsets[:-1]
    slack = 1.0 - np.add.reduceat(chain.lower, starts)
    before = np.cumsum(width) - width
    before -= np.repeat(before[starts], np.diff(chain.branch_offsets))
    out = np.empty_like(chain.lower)
    out[order] = lo + np.clip(np.repeat(slack, np.diff(chain.branch_offsets)) - before, 0.0, width)
    return out


def _visits(chain, probs: np.ndarray, initial: int) -> np.ndarray:
    """(n,) expected visits of each state from ``initial`` in the chain with branch probabilities
    ``probs``, discounted by :data:`DISCOUNT` per step (finite where nature could trap the robot; the
    absorbing states count once): the sum of the discounted state distributions until they carry less
    than :data:`VISITS_TAIL`."""
    n = chain.num_states
    count = np.diff(chain.branch_offsets)
    owner = np.repeat(np.arange(n), count)
    stuck = (count == 1) & (chain.successors[chain.branch_offsets[:-1]] == np.arange(n))  # absorbing
    keep = ~stuck[owner]
    step = DISCOUNT * csr_matrix((probs[keep], (chain.successors[keep], owner[keep])), shape=(n, n))  # transposed
    mass = np.zeros(n)
    mass[initial] = 1.0
    visits = mass.copy()
    for _ in range(VISITS_STEPS):
        mass = step @ mass
        visits += mass
        if mass.sum() < VISITS_TAIL:
            break
    return visits


def _mirrors(A: Abstraction) -> np.ndarray:
    """(S,) the state on the other side of each entry state's edge with the same segment."""
    st, tri = A.states, A.triangulation
    r, back = tri.neighbors[st.triangle, st.edge], tri.back_edges[st.triangle, st.edge]
    return st.first[r, back] + st.counts[st.triangle, st.edge] - 1 - st.segment


def _identity(A: Abstraction, s: int) -> tuple:
    """A state's (triangle, edge, lower end of its span), the same across renumberings; the start
    state's radius."""
    if s == A.start_state:
        return ("start", A.start_radius)
    st = A.states
    return int(st.triangle[s]), int(st.edge[s]), float(st.span[s, 0])


def _candidates(A: Abstraction, scores: np.ndarray, tried: set, count: int) -> np.ndarray:
    """Up to ``count`` states, highest score first, that can be split (entry states, one per edge
    segment) or shrunk (the start state) and were not tried before."""
    mirror = _mirrors(A)
    out: list[int] = []
    seen: set[int] = set()
    for s in np.argsort(-scores, kind="stable"):
        if scores[s] <= 0.0 or len(out) == count:
            break
        s = int(s)
        if s in seen or _identity(A, s) in tried:
            continue
        if s == A.start_state:
            if A.start_radius > MIN_START_RADIUS:
                out.append(s)
            continue
        if _split_point(A, s) is None:
            continue
        seen.update((s, int(mirror[s])))
        out.append(s)
    return np.array(out, dtype=np.int64)


def _split_point(A: Abstraction, s: int) -> float | None:
    """Where a split of state ``s`` puts the new boundary (distance from corner ``e`` of its
    triangle), or None when a piece would be shorter than :data:`MIN_SEGMENT` fine spacings."""
    q, e = int(A.states.triangle[s]), int(A.states.edge[s])
    lo, hi = A.states.span[s]
    length = _length(A, q, e)
    a, b = (0.0 if math.isinf(lo) else lo), (length if math.isinf(hi) else hi)
    shortest = MIN_SEGMENT * float(A.options["h"]) / FACTOR
    if b - a < 2.0 * shortest:
        return None
    return 0.5 * (a + b)


def _length(A: Abstraction, q: int, e: int) -> float:
    """Length of edge ``e`` of ``q``."""
    c = A.triangles[q]
    return float(np.hypot(*(c[(e + 1) % 3] - c[e])))


# ------------------------------------------------------------------------------------------ splits
def split(abstraction: Abstraction, chosen: np.ndarray, *, jobs: int | None = None) -> Abstraction:
    """The abstraction with the entry states ``chosen`` (and their mirrors) split in two, the
    triangles on both sides of their edges recomputed; where ``chosen`` holds the start state, its
    radius halved (down to :data:`~.entry.MIN_START_RADIUS`) and the start triangle recomputed (see
    the module docstring)."""
    started = time.perf_counter()
    A = abstraction
    tri, nb = A.triangulation, A.triangulation.neighbors
    added: dict[tuple[int, int], list[float]] = {}
    changed: set[int] = set()
    radius = A.start_radius
    for s in np.asarray(chosen, dtype=np.int64).tolist():
        if s == A.start_state:
            if radius <= MIN_START_RADIUS:
                raise ValueError(f"the start state's radius is {radius:g} h already, the smallest")
            radius = max(0.5 * radius, MIN_START_RADIUS)
            changed.add(A.start_triangle)
            continue
        t = _split_point(A, s)
        if t is None:
            raise ValueError(f"entry state {s} is too short to split")
        q, e = int(A.states.triangle[s]), int(A.states.edge[s])
        r, j = int(nb[q, e]), int(tri.back_edges[q, e])
        added.setdefault((q, e), []).append(t)
        added.setdefault((r, j), []).append(_length(A, r, j) - t)
        changed.update((q, r))

    def breaks(q: int, k: int, length: float) -> np.ndarray:
        old = A.states.breaks(q, k)
        return np.sort(np.concatenate([old, added[(q, k)]])) if (q, k) in added else old

    h = float(A.options["h"])
    states = entry_states(tri, h, breaks)
    renumber = _renumbering(A.states, states)
    q0 = A.start_triangle
    # the entry states of a triangle are consecutive: one block of the old IMDP each (the changed ones are
    # recomputed below)
    bounds = np.searchsorted(A.states.triangle, np.arange(A.num_triangles + 1))
    intervals = [Rows.pack([]) if q in changed else _renumbered_block(A, int(bounds[q]), int(bounds[q + 1]), renumber)
                 for q in range(A.num_triangles)]
    start_rows = _renumbered_block(A, A.start_state, A.start_state + 1, renumber)
    order = sorted(changed)
    tasks = [(_recompute_args(A, states, order[i: i + TASK], radius),) for i in range(0, len(order), TASK)]
    for out in parallel_map(_recompute_star, tasks, jobs=1 if len(tasks) == 1 else jobs):
        for q, rows, start in out:
            intervals[q] = rows
            if start is not None:
                start_rows = start
    targets = [[k for k in range(3) if nb[q, k] >= 0] for q in range(A.num_triangles)]
    imdp = assemble_imdp(tri, targets, states, intervals, start_rows, q0)
    options = {**A.options, "start_radius": radius,
               "refined": int(A.options.get("refined", 0)) + sum(len(v) for v in added.values()) // 2}
    return dataclasses.replace(A, imdp=imdp, states=states, options=options,
                               seconds=A.seconds + time.perf_counter() - started, _cache={})


def _renumbering(old: EntryStates, new: EntryStates) -> np.ndarray:
    """(S_old + 3,) new number of each old state (a split state: its first piece), then the start,
    failure and unresolved states."""
    out = np.empty(len(old) + 3, dtype=np.int64)
    for s in range(len(old)):
        q, e, lo = int(old.triangle[s]), int(old.edge[s]), old.span[s, 0]
        index = 0 if math.isinf(lo) else int(np.searchsorted(new.breaks(q, e), lo, side="right"))
        out[s] = new.first[q, e] + index
    out[len(old):] = len(new) + np.arange(3)
    return out


def _renumbered_block(A: Abstraction, first: int, end: int, renumber: np.ndarray) -> Rows:
    """The rows of the choices of IMDP states ``first:end``, successors renumbered."""
    m = A.imdp
    c0, c1 = int(m.choice_offsets[first]), int(m.choice_offsets[end])
    b0, b1 = int(m.branch_offsets[c0]), int(m.branch_offsets[c1])
    return Rows(np.diff(m.branch_offsets[c0:c1 + 1]), renumber[m.successors[b0:b1]], m.lower[b0:b1].copy(),
                m.upper[b0:b1].copy())


def _recompute_args(A: Abstraction, states: EntryStates, triangles: list[int], radius: float) -> tuple:
    """What :func:`_recompute` needs for ``triangles`` (plain data, for a worker process)."""
    h, delta = float(A.options["h"]), A.delta
    work = []
    for q in triangles:
        geom = triangle_geometry(A.triangulation, states, q, delta, h, A.workspace.free)
        mine = np.flatnonzero(states.triangle == q)
        work.append((q, geom, A.chain_nodes(q), [A.node_policy(q, a) for a in A.actions(q)],
                     [(int(states.edge[s]), float(states.span[s, 0]), float(states.span[s, 1])) for s in mine]))
    start = (A.start_triangle, np.asarray(A.workspace.start, dtype=float), radius)
    robot = A.workspace.robot
    return (work, A.workspace.free, h, delta, float(robot.sigma), float(robot.umax), int(A.options["directions"]),
            len(states) + 1, len(states) + 2, start)


def _recompute(work: list, free: object, h: float, delta: float, sigma: float, umax: float, directions: int,
               failure: int, unresolved: int, start: tuple[int, np.ndarray, float]) -> list:
    """Worker: per triangle (q, its entry states' intervals, the start state's intervals or None)."""
    out = []
    for q, geom, nodes, policies, mine in work:
        rows, first = triangle_intervals(geom, nodes, policies, mine, free, start[1:] if q == start[0] else None,
                                         h=h, sigma=sigma, umax=umax, directions=directions, delta=delta,
                                         failure=failure, unresolved=unresolved)
        out.append((q, rows, first))
    return out


def _recompute_star(args: tuple) -> list:
    """The task of one group of triangles, with BLAS on one thread (:mod:`bmdp_mc.numerics`)."""
    with one_blas_thread():
        return _recompute(*args[0])
