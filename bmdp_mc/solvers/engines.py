"""How a problem is solved: the solver configurations :class:`IVI` (interval value iteration, native) and
:class:`Storm` (Storm's robust value iteration through stormpy), and the one verb :func:`solve`."""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import ivi, rewards, storm
from ._kernels import KERNELS, selects_compiled
from .problem import Kind, Nature, Problem, Solution

__all__ = ["IVI", "Storm", "Solver", "solve", "solve_natures", "selects_compiled"]


@dataclass(frozen=True)
class IVI:
    """Interval value iteration (:mod:`bmdp_mc.solvers.ivi`, :mod:`bmdp_mc.solvers.rewards`), checked once.

    Attributes
    ----------
    precision, relative : certified error of every unbounded probability: ``|values - exact| <= precision *
        exact`` when ``relative`` (the default, as Storm's and PRISM's), else ``<= precision``.
    complement : the precision applies to ``1 - value`` (for ``G``, ``W``, ``R`` by duality).
    certify : ``"both"``: both ends of the bracket certified; ``"below"``: value iteration from below only,
        its upper end certified only when a cheap candidate passes; ``"lower"``: no candidate tried
        (see :mod:`bmdp_mc.solvers.ivi`). Step-bounded problems: ``"both"`` iterates exactly, the others
        stop once the values settle (sound lower bounds of the step-bounded values).
    max_iterations : give up (``converged=False``, the bracket still certified) after this many iterations
        (expected rewards: per phase).
    kernels : ``"auto"`` (compiled numba kernels on large models when numba is installed), ``"numba"`` or
        ``"numpy"``.
    reward_tolerance : expected rewards stop when no value changes by more than this in one iteration.
    """

    precision: float = ivi.DEFAULT_PRECISION
    relative: bool = True
    complement: bool = False
    certify: str = "both"
    max_iterations: int = 1_000_000
    kernels: str = "auto"
    reward_tolerance: float = 1e-10

    def __post_init__(self) -> None:
        for name in ("precision", "reward_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if self.certify not in ivi.CERTIFY:
            raise ValueError(f"certify must be one of {', '.join(ivi.CERTIFY)}, got {self.certify!r}")
        if self.kernels not in KERNELS:
            raise ValueError(f"kernels must be one of {', '.join(KERNELS)}, got {self.kernels!r}")
        if int(self.max_iterations) != self.max_iterations or self.max_iterations < 0:
            raise ValueError(f"max_iterations must be a non-negative integer, got {self.max_iterations!r}")


@dataclass(frozen=True)
class Storm:
    """Storm's value iteration on the same interval MDP (:mod:`bmdp_mc.solvers.storm`; needs stormpy).

    Attributes
    ----------
    precision, relative : Storm's stopping criterion (absolute unless ``relative``); the default is far
        below the 1e-6 of the cross-check.
    policy : also extract Storm's scheduler.
    """

    precision: float = 1e-12
    relative: bool = False
    policy: bool = True

    def __post_init__(self) -> None:
        if not (self.precision > 0 and math.isfinite(self.precision)):
            raise ValueError(f"precision must be a finite number > 0, got {self.precision!r}")


#: A solver configuration.
Solver = IVI | Storm


def solve(problem: Problem, solver: Solver = IVI()) -> Solution:
    """Solve ``problem`` with ``solver``: the optimal values per state and a policy attaining them."""
    if isinstance(solver, Storm):
        return storm.solve(problem, precision=solver.precision, relative=solver.relative, policy=solver.policy)
    if problem.kind is Kind.REACH:
        return ivi.reachability(problem, precision=solver.precision, relative=solver.relative,
                                complement=solver.complement, certify=solver.certify,
                                max_iterations=solver.max_iterations, kernels=solver.kernels)
    if problem.kind is Kind.NEXT:
        return ivi.next_step(problem, kernels=solver.kernels)
    if problem.kind is Kind.REWARD:
        return rewards.reward(problem, tolerance=solver.reward_tolerance, max_iterations=solver.max_iterations)
    return rewards.cumulative(problem)


def solve_natures(problem: Problem, solver: Solver = IVI()) -> tuple[Solution, Solution]:
    """:func:`solve` with nature pessimistic, then optimistic (the lower and the upper value of a fixed
    controller goal); Storm builds its model once for both."""
    if isinstance(solver, Storm):
        return storm.solve_natures(problem, precision=solver.precision, relative=solver.relative,
                                   policy=solver.policy)
    return (solve(problem.replace(nature=Nature.PESSIMISTIC), solver),
            solve(problem.replace(nature=Nature.OPTIMISTIC), solver))
