"""The Storm adapter: the same interval MDP built in stormpy, solved by Storm's robust value iteration.

Mapping of our modes to Storm's :class:`stormpy.UncertaintyResolutionMode`: nature minimising the
probability is ``ROBUST`` under ``Pmax`` and ``COOPERATIVE`` under ``Pmin``; nature maximising it is
``COOPERATIVE`` under ``Pmax`` and ``ROBUST`` under ``Pmin``.

Storm refuses unbounded reachability on models that are not graph-preserving (some interval
``[0, u]`` with ``u > 0``) but computes step-bounded reachability ``F<=k`` on them (raising
:class:`StormUnsupportedError`; :func:`bmdp_mc.solvers.compare` falls back to ``F<=k`` there). Called
through :func:`bmdp_mc.solvers.solve` with a :class:`~bmdp_mc.solvers.Storm` configuration.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import BmdpError
from ..imdp import IMDP, Rewards
from ..io.stormpy_models import import_stormpy
from ..ragged import ranges
from .problem import Kind, Nature, Problem, Solution

__all__ = ["StormUnsupportedError", "to_storm", "solve", "solve_natures", "absorbing_targets"]

_TARGET, _CONSTRAINT, _REWARD = "target", "constraint", "reward"


class StormUnsupportedError(BmdpError):
    """Storm cannot answer this query on this model (unbounded reachability without graph-preservation)."""


def to_storm(model: IMDP, *, labels: Mapping[str, np.ndarray] | None = None):
    """``model`` as a stormpy ``SparseMdp[Interval]``, with its action names as choice labels.

    State labels are ``labels`` (default: the model's labels) plus ``init`` for the initial state. The
    model goes to Storm as an uncompressed UMB archive written with numpy (:mod:`bmdp_mc.io.umb`) in a
    temporary directory: at 2e6 transitions that takes ~0.2 s, where creating one ``stormpy.Interval``
    per entry for ``SparseMatrixBuilder`` takes ~2 s.
    """
    from ..io.umb import write_umb

    sp = import_stormpy()
    given = model.labels if labels is None else labels
    labelled = model.replace(labels={name: mask for name, mask in given.items() if name != "init"})
    options = sp.io.UmbImportOptions()
    options.build_choice_labeling = True
    with tempfile.TemporaryDirectory(prefix="bmdp_mc_") as tmp:
        path = Path(tmp) / "model.umb"
        write_umb(labelled, path)
        return sp.build_model_from_umb(str(path), options=options)


def solve(problem: Problem, *, precision: float, relative: bool, policy: bool) -> Solution:
    """Storm's values (and, with ``policy``, its scheduler) of ``problem``; see :func:`solve_natures`."""
    started = time.perf_counter()
    values, choices = _StormQuery(problem, precision, relative).solve(problem.nature, with_policy=policy)
    return _solution(values, choices, time.perf_counter() - started)


def solve_natures(problem: Problem, *, precision: float, relative: bool,
                  policy: bool) -> tuple[Solution, Solution]:
    """Storm's solutions of ``problem`` with nature pessimistic, then optimistic, on one Storm model.

    ``precision`` and ``relative``: Storm's stopping criterion of value iteration (absolute unless
    ``relative``); ``policy``: also extract Storm's scheduler (local choice index per state, 0 where Storm
    leaves it undefined, i.e. where every choice attains the value; None for step-bounded queries, whose
    optimal policies depend on the step, and where Storm cannot extract one: ``Pmax`` on interval models
    with end components). Raises :class:`StormUnsupportedError` where Storm refuses the query (unbounded
    properties on models that are not graph-preserving; minimised rewards with end components).
    """
    started = time.perf_counter()
    query = _StormQuery(problem, precision, relative)
    out = []
    for nature in Nature:
        values, choices = query.solve(nature, with_policy=policy)
        out.append(_solution(values, choices, time.perf_counter() - started))
        started = time.perf_counter()
    return out[0], out[1]


def _solution(values: np.ndarray, policy: np.ndarray | None, seconds: float) -> Solution:
    """Storm's answer as a :class:`Solution`: no iteration count, nothing certified."""
    return Solution(values=values, policy=policy, iterations=0, converged=True, seconds=seconds)


class _StormQuery:
    """One reachability query on one Storm model, solvable under either resolution of nature."""

    def __init__(self, problem: Problem, precision: float, relative: bool):
        model, steps, rewards = problem.model, problem.steps, problem.rewards
        next_step = problem.kind is Kind.NEXT
        target, constraint = problem.target, problem.constraint
        if problem.kind is Kind.CUMULATIVE and target is not None:  # Storm's C<=k has no target: absorb it
            model, rewards = absorbing_targets(model, rewards, target)
        if target is None:
            target = np.zeros(model.num_states, dtype=bool)
        maximize = problem.maximize
        if steps is None and not model.is_graph_preserving and not next_step:
            zeros = int(np.count_nonzero((model.lower == 0.0) & (model.upper > 0.0)))
            what, bounded = ("reachability rewards", "C<=k") if rewards is not None else ("reachability", "F<=k")
            raise StormUnsupportedError(
                f"Storm cannot compute unbounded {what} here: {zeros} transitions have lower bound 0 < upper "
                f"bound (the model is not graph-preserving); use the native engine, or both (which compares {bounded})"
            )
        sp = import_stormpy()
        self.sp, self.num_states, self.maximize = sp, model.num_states, maximize
        self.steps = 1 if next_step else steps
        labels = {_TARGET: np.asarray(target, dtype=bool)}
        if constraint is not None:
            labels[_CONSTRAINT] = np.asarray(constraint, dtype=bool)
        self.model = to_storm(model, labels=labels)
        opt = "max" if maximize else "min"
        bound = "" if steps is None else f"<={int(steps)}"
        if next_step:
            text = f'P{opt}=? [X "{_TARGET}"]'
        elif rewards is None:
            left = "true" if constraint is None else f'"{_CONSTRAINT}"'
            text = f'P{opt}=? [{left} U{bound} "{_TARGET}"]'
        else:
            self.model = _with_rewards(sp, self.model, model, rewards)
            path = f'F "{_TARGET}"' if steps is None else f"C{bound}"
            text = f'R{{"{_REWARD}"}}{opt}=? [{path}]'
        self.formula = sp.parse_properties(text)[0]
        self.environment = sp.Environment()
        minmax = self.environment.solver().min_max()
        minmax.method = sp.developer.MinMaxMethod.VALUE_ITERATION
        minmax.precision = sp.Rational(precision)
        minmax.relative_termination_criterion = relative

    def solve(self, nature: Nature, *, with_policy: bool) -> tuple[np.ndarray, np.ndarray | None]:
        robust = (nature is Nature.PESSIMISTIC) == self.maximize
        mode = self.sp.UncertaintyResolutionMode.ROBUST if robust else self.sp.UncertaintyResolutionMode.COOPERATIVE
        with_policy = with_policy and self.steps is None
        try:
            result = self._check(mode, with_policy)
        except RuntimeError as exc:  # Storm cannot extract schedulers of interval models with end components
            if not (with_policy and "NotImplementedException" in str(exc)):
                raise _unsupported(exc)
            try:
                result, with_policy = self._check(mode, False), False
            except RuntimeError as again:
                raise _unsupported(again)
        values = np.asarray(result.get_value_vector(), dtype=float)
        if not with_policy:
            return values, None
        scheduler = result.get_scheduler()
        choices = (scheduler.get_choice(s) for s in range(self.num_states))
        policy = np.fromiter(
            (c.get_deterministic_choice() if c.defined else 0 for c in choices), dtype=np.int64, count=self.num_states
        )
        return values, policy

    def _check(self, mode, scheduler: bool):
        return self.sp.model_checking(
            self.model, self.formula, uncertainty_resolution_mode=mode, extract_scheduler=scheduler, environment=self.environment
        )


def _unsupported(exc: Exception) -> Exception:
    """Storm's refusals of a query (NotImplemented, graph-preservation) as :class:`StormUnsupportedError`."""
    text = str(exc)
    if "NotImplementedException" in text or "graph-preservation" in text:
        from ..io.stormpy_models import condense

        return StormUnsupportedError(f"Storm cannot answer this query: {condense(text)}")
    return exc


def _with_rewards(sp, storm_model, model: IMDP, rewards: Rewards):
    """``storm_model`` (built by :func:`to_storm` from ``model``) with ``rewards`` as its reward model ``reward``."""
    interval = sp.Interval

    def vector(values):
        return None if values is None else [interval(x, x) for x in np.asarray(values, dtype=float).tolist()]

    reward = sp.models.SparseRewardModel[interval](
        optional_state_reward_vector=vector(rewards.state), optional_state_action_reward_vector=vector(rewards.action)
    )
    components = sp.models.SparseModelComponents[interval](
        transition_matrix=storm_model.transition_matrix, state_labeling=storm_model.labeling, reward_models={_REWARD: reward}
    )
    return sp.models.SparseMdp[interval](components)


def absorbing_targets(model: IMDP, rewards: Rewards, target: np.ndarray) -> tuple[IMDP, Rewards]:
    """``model`` with every target state made absorbing (one ``[1,1]`` self-loop) and rewarding nothing there."""
    target = np.asarray(target, dtype=bool)
    keep_choice = ~target[model.choice_state]
    k = np.where(target, 1, np.diff(model.choice_offsets))
    co = np.zeros(model.num_states + 1, dtype=np.int64)
    np.cumsum(k, out=co[1:])
    old = np.flatnonzero(keep_choice)
    blen_old = np.diff(model.branch_offsets)
    # new choice order: per state, its kept choices or one self-loop
    loop_states = np.flatnonzero(target)
    order_state = np.concatenate((model.choice_state[old], loop_states))
    is_loop = np.concatenate((np.zeros(len(old), dtype=bool), np.ones(len(loop_states), dtype=bool)))
    src = np.concatenate((old, np.full(len(loop_states), -1)))
    order = np.lexsort((src, order_state))
    src, is_loop, order_state = src[order], is_loop[order], order_state[order]
    blen = np.where(is_loop, 1, blen_old[np.maximum(src, 0)])
    bo = np.zeros(len(src) + 1, dtype=np.int64)
    np.cumsum(blen, out=bo[1:])
    branches = ranges(model.branch_offsets[np.maximum(src, 0)], np.where(is_loop, 0, blen))
    t = int(bo[-1])
    succ, lo, hi = np.empty(t, dtype=np.int64), np.empty(t), np.empty(t)
    normal = np.repeat(~is_loop, blen)
    succ[normal], lo[normal], hi[normal] = model.successors[branches], model.lower[branches], model.upper[branches]
    succ[~normal], lo[~normal], hi[~normal] = order_state[is_loop], 1.0, 1.0
    names = model.action_names if "absorb" in model.action_names else (*model.action_names, "absorb")
    acts = np.where(is_loop, names.index("absorb"), model.choice_actions[np.maximum(src, 0)])
    state = None if rewards.state is None else np.where(target, 0.0, rewards.state)
    action = None if rewards.action is None else np.where(is_loop, 0.0, np.asarray(rewards.action)[np.maximum(src, 0)])
    absorbed = model.replace(choice_offsets=co, branch_offsets=bo, successors=succ, lower=lo, upper=hi,
                             action_names=names, choice_actions=acts, rewards={})
    return absorbed, Rewards(state=state, action=action)
