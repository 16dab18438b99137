"""What is solved: a :class:`Problem` (a model, a property, the controller's and nature's goals), validated
once, and the :class:`Solution` every solver returns.

The game is the same for every property: at each state the controller picks a choice (maximising or
minimising the value, :class:`Controller`), then nature picks a distribution inside the choice's
intervals (minimising or maximising the value, :class:`Nature`), at every visit. The value is a
probability (:attr:`Kind.REACH`, :attr:`Kind.NEXT`) or an expected reward (:attr:`Kind.REWARD`,
:attr:`Kind.CUMULATIVE`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..imdp import IMDP, Rewards

__all__ = ["Controller", "Nature", "Kind", "Problem", "Solution"]


class Controller(Enum):
    """What the controller does to the value: maximise it (``Pmax``, ``Rmax``) or minimise it."""

    MAX = "max"
    MIN = "min"

    @classmethod
    def of(cls, maximize: bool) -> "Controller":
        """``MAX`` when ``maximize``, else ``MIN``."""
        return cls.MAX if maximize else cls.MIN


class Nature(Enum):
    """How nature resolves the intervals: ``PESSIMISTIC`` minimises the value (probability or reward),
    ``OPTIMISTIC`` maximises it. For ``Pmax`` they are Storm's ROBUST and COOPERATIVE modes, for ``Pmin``
    the other way round."""

    PESSIMISTIC = "min"
    OPTIMISTIC = "max"


class Kind(Enum):
    """The property of a :class:`Problem`."""

    #: ``constraint U target`` (``F target`` without a constraint), ``U<=steps`` when step-bounded.
    REACH = "reach"
    #: ``X target``: the next state satisfies the target.
    NEXT = "next"
    #: ``R[F target]``: the expected reward accumulated until the target.
    REWARD = "reward"
    #: ``R[C<=steps]``: the expected reward of the first ``steps`` steps (the target, if any, absorbing and
    #: reward-free).
    CUMULATIVE = "cumulative"


@dataclass(frozen=True, eq=False)
class Problem:
    """One property of one interval MDP under one controller goal and one resolution of nature.

    Build it with :meth:`reach`, :meth:`next`, :meth:`reward` or :meth:`cumulative`; the fields are
    checked once here (masks of the model's size, a non-negative integer step bound where one is needed,
    rewards for the reward kinds), so solvers need not check them again.

    Attributes
    ----------
    model : the interval MDP.
    kind : the property (:class:`Kind`).
    target : (n,) bool mask of the goal states (None only for a cumulative reward without target).
    constraint : (n,) bool mask of the states an until may pass through (None: every state).
    steps : the step bound: None for unbounded properties, required for cumulative rewards.
    rewards : the reward structure of the reward kinds.
    controller, nature : the players' goals.
    """

    model: IMDP
    kind: Kind
    target: np.ndarray | None
    constraint: np.ndarray | None = None
    steps: int | None = None
    rewards: Rewards | None = None
    controller: Controller = Controller.MAX
    nature: Nature = Nature.PESSIMISTIC

    def __post_init__(self) -> None:
        n = self.model.num_states
        for name in ("target", "constraint"):
            mask = getattr(self, name)
            if mask is None:
                continue
            arr = np.asarray(mask)
            if arr.dtype != bool or arr.shape != (n,):
                raise ValueError(f"{name} must be a bool mask of shape ({n},), got {arr.dtype} {arr.shape}")
            object.__setattr__(self, name, arr)
        if self.target is None and self.kind is not Kind.CUMULATIVE:
            raise ValueError(f"a {self.kind.value} problem needs a target")
        if self.steps is not None:
            if isinstance(self.steps, bool) or int(self.steps) != self.steps or self.steps < 0:
                raise ValueError(f"steps must be a non-negative integer or None, got {self.steps!r}")
            object.__setattr__(self, "steps", int(self.steps))
        if self.kind is Kind.CUMULATIVE and self.steps is None:
            raise ValueError("a cumulative reward needs a step bound")
        if (self.rewards is None) != (self.kind not in (Kind.REWARD, Kind.CUMULATIVE)):
            raise ValueError(f"rewards are given exactly for reward problems, not for a {self.kind.value} problem")
        object.__setattr__(self, "controller", _member(Controller, self.controller, "controller"))
        object.__setattr__(self, "nature", _member(Nature, self.nature, "nature"))

    @classmethod
    def reach(cls, model: IMDP, target: np.ndarray, *, constraint: np.ndarray | None = None,
              steps: int | None = None, controller: Controller | str = Controller.MAX,
              nature: Nature | str = Nature.PESSIMISTIC) -> "Problem":
        """The probability of ``constraint U target`` (``F target`` without ``constraint``; ``U<=steps``)."""
        return cls(model, Kind.REACH, target, constraint, steps, None, controller, nature)

    @classmethod
    def next(cls, model: IMDP, target: np.ndarray, *, controller: Controller | str = Controller.MAX,
             nature: Nature | str = Nature.PESSIMISTIC) -> "Problem":
        """The probability of ``X target``."""
        return cls(model, Kind.NEXT, target, controller=controller, nature=nature)

    @classmethod
    def reward(cls, model: IMDP, rewards: Rewards, target: np.ndarray, *,
               controller: Controller | str = Controller.MAX,
               nature: Nature | str = Nature.PESSIMISTIC) -> "Problem":
        """The expected reward accumulated until ``target`` (``inf`` where it is not reached almost surely)."""
        return cls(model, Kind.REWARD, target, rewards=rewards, controller=controller, nature=nature)

    @classmethod
    def cumulative(cls, model: IMDP, rewards: Rewards, steps: int, *, target: np.ndarray | None = None,
                   controller: Controller | str = Controller.MAX,
                   nature: Nature | str = Nature.PESSIMISTIC) -> "Problem":
        """The expected reward of the first ``steps`` steps (until ``target``, if given)."""
        return cls(model, Kind.CUMULATIVE, target, steps=steps, rewards=rewards, controller=controller,
                   nature=nature)

    @property
    def maximize(self) -> bool:
        """The controller maximises the value."""
        return self.controller is Controller.MAX

    @property
    def is_reward(self) -> bool:
        """The value is an expected reward (else a probability)."""
        return self.kind in (Kind.REWARD, Kind.CUMULATIVE)

    def replace(self, **changes) -> "Problem":
        """A copy with some fields changed (validated again), e.g. ``replace(nature=Nature.OPTIMISTIC)``."""
        return dataclasses.replace(self, **changes)


def _member(enum: type[Enum], value, name: str):
    """``value`` as a member of ``enum`` (given as one, or as its value: ``"min"``, ``"max"``)."""
    try:
        return enum(value)
    except ValueError:
        choices = " or ".join(repr(m.value) for m in enum)
        raise ValueError(f"{name} must be {choices} (or a {enum.__name__}), got {value!r}") from None


@dataclass(frozen=True, eq=False)
class Solution:
    """What :func:`bmdp_mc.solvers.solve` returns, whichever solver ran.

    Attributes
    ----------
    values : (n,) the value per state. Interval value iteration of an unbounded probability: the midpoint
        of the certified bracket ``[below, above]`` when interval iteration certified it; its lower end
        when the optimistic try did, when not ``converged``, and with ``certify="below"``/``"lower"``.
        Expected rewards: ``inf`` where the target is not reached almost surely.
    policy : (n,) local choice index (``0..k_s-1``) per state: an optimal memoryless policy attaining
        ``values`` (step-bounded properties: the optimal first decision with all ``steps`` to go); None
        where the solver gives none (Storm on step-bounded queries, or where it cannot extract one).
    iterations : Bellman iterations performed (0 when unknown: Storm).
    converged : the stopping criterion was met (always True for step-bounded properties).
    seconds : wall-clock time of the solve.
    error_bound : a proven bound on ``|values - exact value|`` over all states (up to floating-point
        rounding); ``inf`` where nothing is certified (expected rewards, Storm, an uncertified upper end).
    below, above : (n,) the certified bracket ``below <= exact value <= above`` (interval value iteration of
        probabilities; None otherwise).
    precision, relative : the precision asked for (interval value iteration of probabilities: when
        ``converged``, ``|values - exact| <= precision * exact`` if ``relative``, else ``<= precision``).
    """

    values: np.ndarray
    policy: np.ndarray | None
    iterations: int
    converged: bool
    seconds: float
    error_bound: float = math.inf
    below: np.ndarray | None = None
    above: np.ndarray | None = None
    precision: float | None = None
    relative: bool = True

    def error_at(self, state: int) -> float:
        """The certified bound on ``|values[state] - exact value|``: the larger distance from ``values`` to an
        end of the bracket there (half the bracket at a midpoint); ``inf`` where no upper end was certified."""
        if self.below is None or self.above is None:
            return self.error_bound
        if self.error_bound == math.inf and self.above[state] > self.below[state]:
            return math.inf
        value = float(self.values[state])
        return max(float(self.above[state]) - value, value - float(self.below[state]))
