"""Expected rewards on interval MDPs: reachability rewards ``R[F target]`` and cumulative rewards ``R[C<=k]``.

The game is that of :mod:`bmdp_mc.solvers.ivi`: the controller maximises or minimises the expected reward,
nature resolves each choice's intervals to minimise (``nature="min"``) or maximise (``"max"``) it. A
state's reward for a step is its state reward plus the reward of the choice taken. As in PRISM and
Storm, a path that never reaches the target has reward infinity, so the value is ``inf`` wherever the
player maximising the reward can keep the probability of reaching the target below 1.

Reachability rewards
--------------------
1. Qualitative precomputation (:class:`bmdp_mc.solvers._graph.Graph`, exact with zero lower bounds): the
   states of finite value ``Y`` are those where the target is reached almost surely when the
   reward-maximiser minimises that probability and the reward-minimiser maximises it. Inside ``Y`` only
   choices that keep nature inside ``Y`` are used (for a minimising controller; a maximising one has no
   others there), and branches out of ``Y`` are dropped (nature gives them no mass).
2. Values on ``Y``: when both players maximise the reward every strategy reaches the target almost
   surely from ``Y``, the Bellman operator ``x = opt_c (r_c + O-opt_c(x))`` has one fixed point, and value
   iteration from 0 converges to it. When a player minimises the reward it may loop forever in a
   zero-reward end component, which value iteration from below would count as 0 (that loop never reaches
   the target: its true reward is infinite). The value is then the *greatest* fixed point, reached by
   value iteration from above: from ``U``, the values of the same game with every reward raised by 1
   (computed from below: there looping costs, so its fixed point is unique), enlarged until
   ``T_{+1}(U) <= U`` certifies ``U`` above them, hence above the value.
3. Stopping rule: the largest absolute change of one iteration ``<= tolerance`` (Storm's criterion with
   ``relative`` off).
4. Policy: a maximising controller's greedy choice attains the value (every strategy reaches the target);
   a minimising controller's, among the choices within ``eps`` of the best, follows an attractor toward
   the target so that it cannot stay forever among equal values. At states of infinite value: a
   maximising controller takes a choice that can leave ``Y``, a minimising one its first choice.

Cumulative rewards ``C<=k``: ``k`` iterations from 0 of the same operator over all states; with a
``target`` the target states are absorbing with reward 0 (the reward collected until the target is
reached or ``k`` steps have passed: the step-bounded counterpart of ``R[F target]``).
"""

from __future__ import annotations

import time
import numpy as np

from ..errors import PropertyError
from ..imdp import IMDP, Rewards
from ..ragged import ranges
from ._bellman import Bellman
from ._graph import Graph
from .problem import Problem, Solution

__all__ = ["choice_rewards", "reward", "cumulative"]

#: Times the upper start vector of the iteration from above is doubled before giving up its certificate.
_CERTIFY_ATTEMPTS = 60


def choice_rewards(model: IMDP, rewards: Rewards) -> np.ndarray:
    """(m,) reward of taking each choice: its state's reward plus the choice's own."""
    out = np.zeros(model.num_choices)
    if rewards.state is not None:
        out += np.asarray(rewards.state, dtype=float)[model.choice_state]
    if rewards.action is not None:
        out += np.asarray(rewards.action, dtype=float)
    if np.any(out < 0) or not np.all(np.isfinite(out)):
        raise PropertyError("rewards must be finite and non-negative")
    return out


def _operator(model: IMDP, graph: Graph, states: np.ndarray, allowed: np.ndarray, keep: np.ndarray,
              *, nature_max: bool, maximize: bool) -> tuple[Bellman, np.ndarray]:
    """The Bellman operator on the allowed choices of ``states`` with the branches ``keep``; also the global
    index of each of its choices."""
    k = graph.k[states]
    choices = ranges(model.choice_offsets[states], k)
    choices = choices[allowed[choices]]
    counts = np.bincount(np.searchsorted(states, graph.cs[choices]), minlength=len(states))
    branches = ranges(model.branch_offsets[choices], graph.blen[choices])
    branches = branches[keep[branches]]
    blen = np.bincount(np.searchsorted(choices, graph.bc[branches]), minlength=len(choices))
    co = np.zeros(len(states) + 1, dtype=np.int64)
    np.cumsum(counts, out=co[1:])
    bo = np.zeros(len(choices) + 1, dtype=np.int64)
    np.cumsum(blen, out=bo[1:])
    bell = Bellman(model.num_states, co, bo, model.successors[branches], model.lower[branches],
                   model.upper[branches], nature_max=nature_max, maximize=maximize)
    return bell, choices


def _step(bell: Bellman, v: np.ndarray, rc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(choice values, state values) of one application of ``x -> opt_c (r_c + O-opt_c(x))``."""
    bell.refresh(v)
    q = bell.choice_values(v) + rc
    return q, bell.state_values(q)


def _iterate(bell: Bellman, v: np.ndarray, F: np.ndarray, rc: np.ndarray, *, limit: int, tolerance: float,
             bounded: bool = False) -> tuple[int, bool, np.ndarray]:
    """Iterate ``v[F] = opt (rc + O(v))`` in place; returns (iterations, converged, last choice values)."""
    bell.sort_all(v)
    q = np.zeros(bell.mf)
    for it in range(1, limit + 1):
        q, new = _step(bell, v, rc)
        change = float(np.max(np.abs(new - v[F]))) if len(F) else 0.0
        v[F] = new
        if not bounded and change <= tolerance:
            return it, True, q
    return limit, bounded, q


def reward(problem: Problem, *, tolerance: float, max_iterations: int) -> Solution:
    """Optimal expected reward accumulated until the target of a :attr:`~bmdp_mc.solvers.problem.Kind.REWARD`
    problem (``R{..}max=? [F target]`` for a maximising controller).

    ``tolerance``: stop when no value changes by more than this in one iteration; ``max_iterations``: per
    phase, ``converged=False`` when reached.
    """
    started = time.perf_counter()
    model, rewards, target, maximize = problem.model, problem.rewards, problem.target, problem.maximize
    nature = problem.nature.value
    n = model.num_states
    rc_all = choice_rewards(model, rewards)
    graph = Graph(model)
    nature_max = nature == "max"
    # the probability game of reaching the target, played by the reward-minimiser (maximising it) and
    # the reward-maximiser (minimising it)
    p_maximize, p_nature_max = not maximize, not nature_max
    candidates = ~target
    positive = graph.positive(target, candidates, maximize=p_maximize, nature_max=p_nature_max)
    finite, _ = graph.almost_sure(target, candidates, positive, maximize=p_maximize, nature_max=p_nature_max)
    F = np.flatnonzero(finite & ~target)
    allowed = graph.stays(finite, p_nature_max)
    keep = finite[model.successors]
    bell, choices = _operator(model, graph, F, allowed, keep, nature_max=nature_max, maximize=maximize)
    rc = rc_all[choices]
    v = np.zeros(n)
    iterations, converged = 0, True
    if len(F):
        if maximize and nature_max:
            iterations, converged, q = _iterate(bell, v, F, rc, limit=max_iterations, tolerance=tolerance)
        else:
            it_up, ok_up = _upper_start(bell, v, F, rc, tolerance, max_iterations)
            it_down, converged, q = _iterate(bell, v, F, rc, limit=max_iterations, tolerance=tolerance)
            iterations, converged = it_up + it_down, converged and ok_up
        q, _ = _step(bell, v, rc)
    else:
        q = np.zeros(0)
    policy = _policy(model, graph, bell, choices, F, q, v, target, finite, allowed,
                     maximize=maximize, nature_max=p_nature_max, tolerance=tolerance)
    v[~finite] = np.inf
    return Solution(values=v, policy=policy, iterations=iterations, converged=converged,
                    seconds=time.perf_counter() - started, precision=tolerance, relative=False)


def _upper_start(bell: Bellman, v: np.ndarray, F: np.ndarray, rc: np.ndarray, tolerance: float,
                 max_iterations: int) -> tuple[int, bool]:
    """Put into ``v[F]`` a vector ``U`` above the value with ``T(U) <= U`` (see the module docstring, step 2)."""
    iterations, converged, _ = _iterate(bell, v, F, rc + 1.0, limit=max_iterations, tolerance=tolerance)
    u = v[F] * (1 + 1e-6) + 1e-6
    for _ in range(_CERTIFY_ATTEMPTS):
        v[F] = u
        _, image = _step(bell, v, rc + 1.0)
        if np.all(image <= u):
            return iterations, converged
        u = 2 * u + 1
    return iterations, False


def _policy(model, graph, bell, choices, F, q, v, target, finite, allowed, *, maximize, nature_max, tolerance):
    co = model.choice_offsets
    pol = co[:-1].copy()
    if len(F):
        lco = bell.co
        best = bell.state_values(q)
        rep = np.repeat(np.arange(len(F)), np.diff(lco))
        sign = 1.0 if maximize else -1.0
        hit = np.flatnonzero(sign * q >= sign * best[rep])
        first = np.full(len(F), -1, dtype=np.int64)
        first[rep[hit][::-1]] = hit[::-1]
        pol[F] = choices[first]
        if not maximize:
            eps = max(1e-9, 100 * tolerance) * max(1.0, float(np.max(np.abs(best))))
            near = np.zeros(model.num_choices, dtype=bool)
            near[choices[q <= best[rep] + eps]] = True
            candidates = np.zeros(model.num_states, dtype=bool)
            candidates[F] = True
            _, witness = graph.attractor(target, candidates, controller_exists=True, nature_max=nature_max,
                                         allowed=near & allowed)
            got = F[witness[F] >= 0]
            pol[got] = witness[got]
    infinite = np.flatnonzero(~finite)
    if maximize and len(infinite):
        ch = ranges(co[infinite], graph.k[infinite])
        leaves = ~allowed[ch]
        pol[graph.cs[ch[leaves]][::-1]] = ch[leaves][::-1]
    return pol - co[:-1]


def cumulative(problem: Problem) -> Solution:
    """Optimal expected reward of the first ``steps`` steps of a :attr:`~bmdp_mc.solvers.problem.Kind.CUMULATIVE`
    problem (``R{..}max=? [C<=steps]``); with a target, target states are absorbing with reward 0 (reward
    until the target or ``steps`` steps)."""
    started = time.perf_counter()
    model, rewards, steps, target = problem.model, problem.rewards, problem.steps, problem.target
    maximize, nature = problem.maximize, problem.nature.value
    n = model.num_states
    rc_all = choice_rewards(model, rewards)
    graph = Graph(model)
    free = np.ones(n, dtype=bool) if target is None else ~np.asarray(target, dtype=bool)
    F = np.flatnonzero(free)
    everything = np.ones(max(model.num_choices, model.num_transitions), dtype=bool)
    bell, choices = _operator(model, graph, F, everything, everything, nature_max=nature == "max", maximize=maximize)
    rc = rc_all[choices]
    v = np.zeros(n)
    q = np.zeros(bell.mf)
    if len(F) and steps:
        _, _, q = _iterate(bell, v, F, rc, limit=int(steps), tolerance=0.0, bounded=True)
    pol = model.choice_offsets[:-1].copy()
    if len(F) and steps:
        best = bell.state_values(q)
        rep = np.repeat(np.arange(len(F)), np.diff(bell.co))
        sign = 1.0 if maximize else -1.0
        hit = np.flatnonzero(sign * q >= sign * best[rep])
        first = np.full(len(F), -1, dtype=np.int64)
        first[rep[hit][::-1]] = hit[::-1]
        pol[F] = choices[first]
    return Solution(values=v, policy=pol - model.choice_offsets[:-1], iterations=int(steps), converged=True,
                    seconds=time.perf_counter() - started)
