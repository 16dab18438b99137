"""Monte Carlo validation of an abstraction against the continuous SDE, under the switching rule.

For random (triangle, action) pairs, Euler-Maruyama paths run under the local controller from a start
point until they leave the triangle's domain or touch an obstacle
(:mod:`~bmdp_mc.abstraction.montecarlo`); each exit is classified as the abstraction does (the
neighbour's entry state, failure or unresolved, :func:`~.entry.landing_columns`). Two kinds of start:

* **entry** points: on the entry line of a random edge with a free neighbour (the switching depth
  inside it), half of them uniform along the part of the line where a hand-over is resolved, half
  within 0.1 of an end of the edge; compared with the intervals of the entry state the point belongs to;
* **interior** points: uniform in the triangle; compared with the intervals the abstraction gives a
  start state there (:func:`~.start.point_intervals`).

Per successor the simulated frequency ``f`` is inside when ``lo - 3 se <= f <= hi + 3 se`` with
``se = sqrt(p (1 - p) / K)`` at the Agresti-Coull estimate ``p = (K f + 2) / (K + 4)``. Successors
the state's intervals do not list (merged into unresolved by pruning) count as unresolved. The
chain's own prediction at the start point (``exit_distribution``) gives the gap ``|pred - f|``, also
in units of the standard error (``max_z``; sampling noise alone gives about 3.5 over a few hundred checks).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .entry import domain_planes, landing_columns
from .model import Abstraction
from .montecarlo import edge_frames, simulate_local_exits
from .start import point_intervals

__all__ = ["ValidationReport", "PairCheck", "validate", "START_MODES", "entry_point"]

#: Which start points a validation draws: entry points, interior points, or one of each per pair.
START_MODES: tuple[str, ...] = ("both", "entry", "interior")


@dataclass
class PairCheck:
    """One (triangle, action, start) check: per successor state its interval, prediction and frequency."""

    triangle: int
    action: int
    kind: str
    state: int | None
    start: list[float]
    successors: list[int]
    lower: list[float]
    upper: list[float]
    predicted: list[float]
    frequency: list[float]
    inside: list[bool]
    unexited: int
    edge_distance: float | None = None

    @property
    def gap(self) -> float:
        """Largest ``|predicted - frequency|`` over the successors."""
        return float(np.max(np.abs(np.subtract(self.predicted, self.frequency))))


def _share(checks: list[PairCheck]) -> tuple[int, float]:
    inside = [b for p in checks for b in p.inside]
    return len(inside), (float(np.mean(inside)) if inside else 1.0)


@dataclass
class ValidationReport:
    """Summary over all checks: share of successor frequencies inside their intervals (all, entry
    starts, interior starts), prediction gaps."""

    pairs: list[PairCheck]
    paths: int
    dt: float
    seed: int
    start: str
    seconds: float
    checks: int = field(init=False)
    share_inside: float = field(init=False)
    checks_entry: int = field(init=False)
    share_inside_entry: float = field(init=False)
    checks_interior: int = field(init=False)
    share_inside_interior: float = field(init=False)
    max_gap: float = field(init=False)
    mean_gap: float = field(init=False)
    max_z: float = field(init=False)
    max_excess: float = field(init=False)

    def __post_init__(self) -> None:
        self.checks, self.share_inside = _share(self.pairs)
        self.checks_entry, self.share_inside_entry = _share([p for p in self.pairs if p.kind == "entry"])
        self.checks_interior, self.share_inside_interior = _share([p for p in self.pairs if p.kind == "interior"])
        gaps = [p.gap for p in self.pairs]
        self.max_gap = float(max(gaps, default=0.0))
        self.mean_gap = float(np.mean(gaps)) if gaps else 0.0
        z = [abs(pr - f) / float(_standard_error(np.array(pr), self.paths))
             for p in self.pairs for pr, f in zip(p.predicted, p.frequency)]
        self.max_z = float(max(z, default=0.0))
        excess = [max(lo - f, f - hi, 0.0) for p in self.pairs for lo, hi, f in zip(p.lower, p.upper, p.frequency)]
        self.max_excess = float(max(excess, default=0.0))

    def to_dict(self) -> dict:
        """JSON-ready form (summary and every check)."""
        d = asdict(self)
        for p, dp in zip(self.pairs, d["pairs"]):
            dp["gap"] = p.gap
        return d

    def summary(self) -> str:
        """Three lines: interval coverage overall and per kind of start, prediction gaps."""
        return (
            f"{len(self.pairs)} checks x {self.paths} paths (dt {self.dt:g}, start {self.start}): "
            f"{self.share_inside:.2%} of {self.checks} successor frequencies inside [lo, hi] +- 3 se "
            f"(largest excess {self.max_excess:.4f})\n"
            f"entry starts: {self.share_inside_entry:.2%} of {self.checks_entry}; "
            f"interior starts: {self.share_inside_interior:.2%} of {self.checks_interior}\n"
            f"prediction gap |exit_distribution - frequency|: max {self.max_gap:.4f}, mean {self.mean_gap:.4f} "
            f"(largest gap / standard error {self.max_z:.2f})"
        )


def _standard_error(freq: np.ndarray, paths: int) -> np.ndarray:
    p = (freq * paths + 2.0) / (paths + 4.0)
    return np.sqrt(p * (1.0 - p) / paths)


def simulate_successors(a: Abstraction, q: int, action: int, start: np.ndarray, *, paths: int, dt: float,
                        rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """Successor state reached by each of ``paths`` simulated paths from ``start`` under (``q``,
    ``action``), and the number of paths still inside after the time cap (left out)."""
    delta = a.delta
    geom = a.geometry(q)
    domain = a.domain(q)
    free = a.workspace.free
    sample = simulate_local_exits(
        domain, lambda x: a.control(q, action, x), np.repeat(start[None, :], paths, axis=0),
        sigma=float(a.workspace.robot.sigma), dt=dt, rng=rng, blocked=lambda x: ~a.workspace.in_free(x),
    )
    done = sample.edge >= 0
    side, point = sample.edge[done], sample.point[done]
    normal, offset = domain_planes(geom.corners, geom.interior, delta)
    at_side = side < 3
    k = side[at_side]
    d = np.einsum("md,md->m", point[at_side], normal[k]) - offset[k]
    point[at_side] -= d[:, None] * normal[k]  # a bridge crossing ends inside: its foot on the side
    succ = np.full(len(side), a.failure, dtype=np.int64)
    succ[at_side] = landing_columns(geom, free, k, point[at_side], a.failure, a.unresolved)
    return succ, int(np.count_nonzero(~done))


def check_pair(
    abstraction: Abstraction, q: int, action: int, start: np.ndarray, *, kind: str, paths: int, dt: float,
    rng: np.random.Generator,
) -> PairCheck:
    """Simulate ``paths`` paths of the pair from ``start`` and compare them with the abstraction."""
    a = abstraction
    reached, unexited = simulate_successors(a, q, action, start, paths=paths, dt=dt, rng=rng)
    if kind == "entry":
        state = a.entry_state(q, start)
        intervals = a.state_intervals(state, action)
    else:
        state = None
        intervals = point_intervals(a, q, action, start)
    predicted = {s: float(v[0]) for s, v in a.exit_distribution(q, action, start[None, :]).items()}
    if a.unresolved in intervals:  # successors merged into unresolved by pruning
        reached = np.where(np.isin(reached, list(intervals)), reached, a.unresolved)
        merged = sum(v for s, v in predicted.items() if s not in intervals)
        predicted = {s: v for s, v in predicted.items() if s in intervals}
        predicted[a.unresolved] = predicted.get(a.unresolved, 0.0) + merged
    total = max(len(reached), 1)
    succ = sorted(set(intervals) | {s for s, v in predicted.items() if v > 0} | set(int(s) for s in reached))
    freq = np.array([np.count_nonzero(reached == s) / total for s in succ])
    lo = np.array([intervals.get(s, (0.0, 0.0))[0] for s in succ])
    hi = np.array([intervals.get(s, (0.0, 0.0))[1] for s in succ])
    pred = np.array([predicted.get(s, 0.0) for s in succ])
    se = _standard_error(freq, total)
    inside = (freq >= lo - 3 * se) & (freq <= hi + 3 * se)
    normal, offset = edge_frames(a.triangles[q])
    distance = float((start @ normal.T - offset).min())
    return PairCheck(
        triangle=int(q), action=int(action), kind=kind, state=state, start=[float(v) for v in start],
        successors=[int(s) for s in succ], lower=lo.tolist(), upper=hi.tolist(), predicted=pred.tolist(),
        frequency=freq.tolist(), inside=inside.tolist(), unexited=unexited, edge_distance=distance,
    )


def random_point(corners: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random point of the triangle ``corners`` (3, 2)."""
    r1, r2 = rng.random(2)
    s = np.sqrt(r1)
    return (1 - s) * corners[0] + s * (1 - r2) * corners[1] + s * r2 * corners[2]


def entry_point(a: Abstraction, q: int, rng: np.random.Generator, *, near_end: bool) -> np.ndarray:
    """A random point of an entry line of ``q`` where a robot can be handed to ``q``: on the line
    :attr:`~.model.Abstraction.delta` inside a random edge with a free neighbour, inside the domain of
    that neighbour, more than ``delta`` inside the other sides of the domain of ``q`` (a resolved
    hand-over) and in the free space; ``near_end``: within 0.1 of an end of the edge where there is such
    a point (else anywhere on the line: on coarse lattices the resolved part can end farther in)."""
    nb = a.triangulation.neighbors[q]
    edges = [k for k in range(3) if nb[k] >= 0]
    normal, offset = a.domain_half_planes
    for near in ((True, False) if near_end else (False,)):
        for _ in range(1000):
            k = edges[int(rng.integers(len(edges)))]
            p0, p1 = a.triangles[q, k], a.triangles[q, (k + 1) % 3]
            length = float(np.hypot(*(p1 - p0)))
            u = (p1 - p0) / length
            inward = np.array([-u[1], u[0]])
            if near:
                t = float(rng.uniform(-0.05, 0.1))
                t = t if rng.random() < 0.5 else length - t
            else:
                t = float(rng.uniform(-2 * a.delta, length + 2 * a.delta))
            x = p0 + t * u + a.delta * inward
            r = int(nb[k])
            inside = (all(float(x @ normal[r][j] - offset[r][j]) > -1e-9 for j in range(3))
                      and all(float(x @ normal[q][j] - offset[q][j]) > a.delta for j in range(3)))
            if inside and bool(a.workspace.in_free(x[None])[0]):
                return x
    raise ValueError(f"no entry point found for triangle {q}")


def validate(
    abstraction: Abstraction,
    *,
    pairs: int = 100,
    paths: int = 2000,
    seed: int = 0,
    dt: float = 1e-3,
    start: str = "both",
) -> ValidationReport:
    """Check ``pairs`` random (triangle, action) pairs with ``paths`` simulated paths per start point
    (one entry and one interior start per pair for ``start="both"``)."""
    if start not in START_MODES:
        raise ValueError(f"start must be one of {START_MODES}, got {start!r}")
    started = time.perf_counter()
    a = abstraction
    rng = np.random.default_rng(seed)
    with_actions = [q for q in range(a.num_triangles) if a.actions(q)]
    checks = []
    for i in range(pairs):
        q = int(rng.choice(with_actions))
        acts = a.actions(q)
        action = acts[int(rng.integers(len(acts)))]
        if start in ("both", "entry"):
            point = entry_point(a, q, rng, near_end=bool(i % 2))
            checks.append(check_pair(a, q, action, point, kind="entry", paths=paths, dt=dt, rng=rng))
        if start in ("both", "interior"):
            point = random_point(a.triangles[q], rng)
            checks.append(check_pair(a, q, action, point, kind="interior", paths=paths, dt=dt, rng=rng))
    return ValidationReport(pairs=checks, paths=paths, dt=dt, seed=seed, start=start,
                            seconds=time.perf_counter() - started)
