"""The cross-check: the same problem solved natively and by Storm, under both resolutions of nature.

Storm refuses unbounded properties on models that are not graph-preserving (some interval ``[0, u]``
with ``u > 0``) but computes step-bounded ones there: :func:`compare` then compares ``F<=k`` (or, for
expected rewards, ``C<=k`` on the model with absorbing, reward-free targets) with ``k`` =
:data:`FALLBACK_STEPS`, and says which; zero lower bounds are never changed.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from .engines import IVI, Storm, solve_natures
from .problem import Kind, Problem
from .storm import StormUnsupportedError, absorbing_targets

__all__ = ["FALLBACK_STEPS", "CrossCheck", "compare"]

#: Step bound of the comparison on models that are not graph-preserving (unless the query has its own).
FALLBACK_STEPS = 100


@dataclass(frozen=True, eq=False)
class CrossCheck:
    """The values the native solver and Storm computed for the same query, and how far apart they are.

    Attributes
    ----------
    comparison : ``"unbounded"``, ``"next"`` or ``"bounded k=<steps>"``, the query that was compared.
    steps : step bound of the compared query, ``None`` when unbounded.
    native_lower, native_upper : (n,) native values, nature pessimistic / optimistic.
    storm_lower, storm_upper : (n,) Storm's values of the same query.
    native_seconds : time the native solver took for the compared query (0 when its values were given).
    storm_seconds : time Storm took, building its model included.
    """

    comparison: str
    steps: int | None
    native_lower: np.ndarray
    native_upper: np.ndarray
    storm_lower: np.ndarray
    storm_upper: np.ndarray
    native_seconds: float = 0.0
    storm_seconds: float = 0.0

    @property
    def max_abs_diff(self) -> float:
        """Largest ``|native - Storm|`` over all states and both resolutions (equal infinities differ by 0)."""
        return max(_max_diff(self.native_lower, self.storm_lower), _max_diff(self.native_upper, self.storm_upper))


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    same = a == b
    with np.errstate(invalid="ignore"):
        return float(np.max(np.where(same, 0.0, np.abs(a - b)), initial=0.0))


def compare(problem: Problem, native: IVI = IVI(), storm: Storm = Storm(), *,
            fallback_steps: int = FALLBACK_STEPS,
            given: tuple[np.ndarray, np.ndarray] | None = None) -> CrossCheck:
    """Solve ``problem`` with both solvers, nature pessimistic and optimistic (``problem.nature`` is not
    used), where Storm cannot on the step-bounded fallback (see the module docstring).

    ``given`` may pass the native (pessimistic, optimistic) values of the problem itself, reused when the
    problem itself is compared.
    """
    storm = dataclasses.replace(storm, policy=False)  # the values are compared, not the schedulers
    if problem.is_reward:
        return _compare_rewards(problem, native, storm, fallback_steps, given)
    steps = problem.steps
    bounded = steps is None and not problem.model.is_graph_preserving and problem.kind is not Kind.NEXT
    compared = problem.replace(steps=fallback_steps) if bounded else problem
    start = time.perf_counter()
    if given is None or bounded:
        low, high = solve_natures(compared, native)
        given = (low.values, high.values)
    solved = time.perf_counter()
    storm_low, storm_high = solve_natures(compared, storm)
    kind = "next" if problem.kind is Kind.NEXT else "unbounded" if compared.steps is None else f"bounded k={compared.steps}"
    return CrossCheck(
        comparison=kind, steps=compared.steps,
        native_lower=np.asarray(given[0], dtype=float), native_upper=np.asarray(given[1], dtype=float),
        storm_lower=storm_low.values, storm_upper=storm_high.values,
        native_seconds=solved - start, storm_seconds=time.perf_counter() - solved,
    )


def _compare_rewards(problem: Problem, native: IVI, storm: Storm, fallback_steps: int,
                     given: tuple[np.ndarray, np.ndarray] | None) -> CrossCheck:
    """:func:`compare` of an expected reward: ``R[F target]`` where Storm answers it, else ``R[C<=k]`` on the
    model with the target states absorbing and reward-free (the reward collected until the target or
    ``k`` steps, which native and Storm compute alike)."""
    start = time.perf_counter()
    if problem.kind is Kind.CUMULATIVE or problem.model.is_graph_preserving:
        try:
            storm_low, storm_high = solve_natures(problem, storm)
        except StormUnsupportedError:
            if problem.kind is Kind.CUMULATIVE:
                raise
        else:
            solved = time.perf_counter()
            if given is None:
                low, high = solve_natures(problem, native)
                given = (low.values, high.values)
            return CrossCheck(
                comparison="unbounded" if problem.steps is None else f"bounded k={problem.steps}",
                steps=problem.steps,
                native_lower=np.asarray(given[0], dtype=float), native_upper=np.asarray(given[1], dtype=float),
                storm_lower=storm_low.values, storm_upper=storm_high.values,
                native_seconds=time.perf_counter() - solved, storm_seconds=solved - start,
            )
    absorbed, absorbed_rewards = absorbing_targets(problem.model, problem.rewards, problem.target)
    start = time.perf_counter()
    low, high = solve_natures(Problem.cumulative(absorbed, absorbed_rewards, fallback_steps, target=problem.target,
                                                 controller=problem.controller), native)
    solved = time.perf_counter()
    storm_low, storm_high = solve_natures(Problem.cumulative(absorbed, absorbed_rewards, fallback_steps,
                                                             controller=problem.controller), storm)
    return CrossCheck(
        comparison=f"bounded k={fallback_steps}", steps=fallback_steps,
        native_lower=low.values, native_upper=high.values,
        storm_lower=storm_low.values, storm_upper=storm_high.values,
        native_seconds=solved - start, storm_seconds=time.perf_counter() - solved,
    )
