"""Monte Carlo validation of an abstraction against the continuous SDE.

For random (triangle, action) pairs and a random start point per pair (uniform in the triangle, or a
random chain node), ``paths`` Euler-Maruyama paths run under the local controller until they leave
the triangle (:mod:`~bmdp_mc.abstraction.montecarlo`). Per successor the simulated frequency ``f`` is
compared with

* the interval ``[lo, hi]``: inside when within 3 standard errors, ``lo - 3 se <= f <= hi + 3 se``
  with ``se = sqrt(p (1 - p) / K)`` at the Agresti-Coull estimate ``p = (K f + 2) / (K + 4)``
  (so that ``f = 0`` or ``1`` does not give a zero error);
* the chain's own prediction ``exit_distribution`` at the start point: the gap ``|pred - f|``, also in
  units of the standard error at ``p = pred`` (``max_z``: the sampling noise alone gives about 3.5
  over a few hundred checks, so the gap goal needs enough paths: 3.5 se <= 0.03 takes ~3500).

Each pair records its start's distance to the nearest edge (``edge_distance``, in lattice spacings
``h``). The intervals bound the exit probabilities of starts at least ``covered_distance`` = margin +
``h / FACTOR`` from the edges (:mod:`~bmdp_mc.abstraction.boundary`); the report gives the share
inside for those starts separately (``share_inside_beyond`` over ``checks_beyond``). Closer to an edge
the exit probability through it tends to 1, so some starts there fall outside any useful interval.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .model import Abstraction
from .montecarlo import simulate_local_exits
from .boundary import edge_distance
from .intervals import merge_exits, successors_of

__all__ = ["ValidationReport", "PairCheck", "validate", "START_MODES"]

#: Where the start point of a pair is drawn: uniformly in the triangle, or among its chain nodes.
START_MODES: tuple[str, ...] = ("uniform", "node")


@dataclass
class PairCheck:
    """One (triangle, action) pair: per successor its interval, prediction and simulated frequency."""

    triangle: int
    action: int
    start: list[float]
    successors: list[int]
    lower: list[float]
    upper: list[float]
    predicted: list[float]
    frequency: list[float]
    inside: list[bool]
    unexited: int
    chain: list[float] | None = None
    edge_distance: float | None = None

    @property
    def chain_gap(self) -> float | None:
        """For a start at a chain node: largest ``|chain value - frequency|`` (the node's own
        distribution, without the refinement near edges)."""
        if self.chain is None:
            return None
        return float(np.max(np.abs(np.subtract(self.chain, self.frequency))))

    @property
    def gap(self) -> float:
        """Largest ``|predicted - frequency|`` over the successors."""
        return float(np.max(np.abs(np.subtract(self.predicted, self.frequency))))


@dataclass
class ValidationReport:
    """Summary over all pairs: share of successor frequencies inside their intervals, prediction gaps."""

    pairs: list[PairCheck]
    paths: int
    dt: float
    seed: int
    start: str
    seconds: float
    checks: int = field(init=False)
    share_inside: float = field(init=False)
    max_gap: float = field(init=False)
    mean_gap: float = field(init=False)
    max_z: float = field(init=False)
    max_chain_gap: float | None = field(init=False)
    mean_chain_gap: float | None = field(init=False)
    covered_distance: float | None = None
    checks_beyond: int | None = field(init=False)
    share_inside_beyond: float | None = field(init=False)

    def __post_init__(self) -> None:
        inside = [b for p in self.pairs for b in p.inside]
        self.checks = len(inside)
        self.share_inside = float(np.mean(inside)) if inside else 1.0
        if self.covered_distance is None:
            self.checks_beyond = self.share_inside_beyond = None
        else:
            beyond = [b for p in self.pairs if p.edge_distance >= self.covered_distance for b in p.inside]
            self.checks_beyond = len(beyond)
            self.share_inside_beyond = float(np.mean(beyond)) if beyond else 1.0
        gaps = [p.gap for p in self.pairs]
        self.max_gap = float(max(gaps, default=0.0))
        self.mean_gap = float(np.mean(gaps)) if gaps else 0.0
        # the gaps in units of the simulation's standard error: about 3.5 at most for a perfect
        # prediction over a few hundred checks; much larger values mean a real disagreement
        z = [
            abs(pr - f) / float(_standard_error(np.array(pr), self.paths))
            for p in self.pairs
            for pr, f in zip(p.predicted, p.frequency)
        ]
        self.max_z = float(max(z, default=0.0))
        chain = [p.chain_gap for p in self.pairs if p.chain is not None]
        self.max_chain_gap = float(max(chain)) if chain else None
        self.mean_chain_gap = float(np.mean(chain)) if chain else None

    def to_dict(self) -> dict:
        """JSON-ready form (summary and every pair)."""
        d = asdict(self)
        for p, dp in zip(self.pairs, d["pairs"]):
            dp["gap"] = p.gap
            dp["chain_gap"] = p.chain_gap
        return d

    def summary(self) -> str:
        """Two or three lines: interval coverage, prediction gaps (and the nodes' own values' gaps)."""
        chain = (
            f"\nchain values at the start nodes: gap max {self.max_chain_gap:.4f}, mean {self.mean_chain_gap:.4f}"
            if self.max_chain_gap is not None
            else ""
        )
        beyond = (
            f"; from starts at least {self.covered_distance:.3g} h from the edges: {self.share_inside_beyond:.2%} "
            f"of {self.checks_beyond}"
            if self.covered_distance is not None
            else ""
        )
        return (
            f"{len(self.pairs)} pairs x {self.paths} paths (dt {self.dt:g}, start {self.start}): "
            f"{self.share_inside:.2%} of {self.checks} successor frequencies inside [lo, hi] +- 3 se{beyond}\n"
            f"prediction gap |exit_distribution - frequency|: max {self.max_gap:.4f}, mean {self.mean_gap:.4f} "
            f"(largest gap / standard error {self.max_z:.2f})" + chain
        )


def _standard_error(freq: np.ndarray, paths: int) -> np.ndarray:
    p = (freq * paths + 2.0) / (paths + 4.0)
    return np.sqrt(p * (1.0 - p) / paths)


def check_pair(
    abstraction: Abstraction, q: int, action: int, start: np.ndarray, *, paths: int, dt: float, rng: np.random.Generator
) -> PairCheck:
    """Simulate ``paths`` paths of the pair from ``start`` and compare them with the abstraction."""
    a = abstraction
    sample = simulate_local_exits(
        a.triangles[q],
        lambda x: a.control(q, action, x),
        np.repeat(start[None, :], paths, axis=0),
        sigma=float(a.workspace.robot.sigma),
        dt=dt,
        rng=rng,
    )
    edge_succ = successors_of(a.triangulation.neighbors[q], a.failure)
    reached = edge_succ[sample.edge[sample.edge >= 0]]
    intervals = a.intervals(q, action)
    predicted = a.exit_distribution(q, action, start[None, :])
    succ = sorted(set(intervals) | set(predicted) | set(int(s) for s in reached))
    freq = np.array([np.count_nonzero(reached == s) / paths for s in succ])
    lo = np.array([intervals.get(s, (0.0, 0.0))[0] for s in succ])
    hi = np.array([intervals.get(s, (0.0, 0.0))[1] for s in succ])
    pred = np.array([float(predicted.get(s, np.zeros(1))[0]) for s in succ])
    chain = None
    gap, nearest = a._tree(q).query(start)
    if gap <= 1e-9 * float(a.options["h"]):
        node = a.node_exits(q, action)[nearest][None, :]
        own = merge_exits(node, edge_succ)
        chain = [float(own[1][0, list(own[0]).index(s)]) if s in own[0] else 0.0 for s in succ]
    se = _standard_error(freq, paths)
    inside = (freq >= lo - 3 * se) & (freq <= hi + 3 * se)
    distance = float(edge_distance(a.triangles[q], start[None, :])[0]) / float(a.options["h"])
    return PairCheck(
        triangle=int(q),
        action=int(action),
        start=[float(v) for v in start],
        successors=[int(s) for s in succ],
        lower=lo.tolist(),
        upper=hi.tolist(),
        predicted=pred.tolist(),
        frequency=freq.tolist(),
        inside=inside.tolist(),
        unexited=int(np.count_nonzero(sample.edge < 0)),
        chain=chain,
        edge_distance=distance,
    )


def random_point(corners: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random point of the triangle ``corners`` (3, 2)."""
    r1, r2 = rng.random(2)
    s = np.sqrt(r1)
    return (1 - s) * corners[0] + s * (1 - r2) * corners[1] + s * r2 * corners[2]


def validate(
    abstraction: Abstraction,
    *,
    pairs: int = 100,
    paths: int = 2000,
    seed: int = 0,
    dt: float = 1e-3,
    start: str = "uniform",
) -> ValidationReport:
    """Check ``pairs`` random (triangle, action) pairs with ``paths`` simulated paths each."""
    if start not in START_MODES:
        raise ValueError(f"start must be one of {START_MODES}, got {start!r}")
    started = time.perf_counter()
    a = abstraction
    rng = np.random.default_rng(seed)
    with_actions = [q for q in range(a.num_triangles) if a.actions(q)]
    checks = []
    for _ in range(pairs):
        q = int(rng.choice(with_actions))
        acts = a.actions(q)
        action = acts[int(rng.integers(len(acts)))]
        if start == "uniform":
            point = random_point(a.triangles[q], rng)
        else:
            nodes = a.chain_nodes(q)
            point = nodes[int(rng.integers(len(nodes)))]
        checks.append(check_pair(a, q, action, point, paths=paths, dt=dt, rng=rng))
    margin = a.options.get("margin")
    covered = None if margin is None else float(margin) + 1.0 / float(a.options["strip_factor"])
    return ValidationReport(
        pairs=checks, paths=paths, dt=dt, seed=seed, start=start, seconds=time.perf_counter() - started,
        covered_distance=covered,
    )
