"""The Storm adapter: the same interval MDP built in stormpy, solved by Storm's robust value iteration.

Mapping of our modes to Storm's :class:`stormpy.UncertaintyResolutionMode`: nature minimising the
probability is ``ROBUST`` under ``Pmax`` and ``COOPERATIVE`` under ``Pmin``; nature maximising it is
``COOPERATIVE`` under ``Pmax`` and ``ROBUST`` under ``Pmin``.

Storm refuses unbounded reachability on models that are not graph-preserving (some interval
``[0, u]`` with ``u > 0``) but computes step-bounded reachability ``F<=k`` on them. :func:`cross_check`
therefore compares the native solver with Storm on the unbounded values when Storm can compute them
and on the ``F<=k`` values otherwise, and says which; zero lower bounds are never changed.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import BmdpError
from ..imdp import IMDP, Rewards
from ..io.stormpy_models import import_stormpy
from ._graph import ranges

__all__ = [
    "DEFAULT_PRECISION",
    "FALLBACK_STEPS",
    "StormUnsupportedError",
    "CrossCheck",
    "to_storm",
    "storm_reachability",
    "storm_interval",
    "cross_check",
    "storm_reward_interval",
    "absorbing_targets",
    "cross_check_reward",
]

#: Absolute stopping threshold of Storm's value iteration: far below the 1e-6 of the cross-check.
DEFAULT_PRECISION = 1e-12
#: Step bound of the comparison on models that are not graph-preserving (unless the query has its own).
FALLBACK_STEPS = 100

_TARGET, _CONSTRAINT, _REWARD = "target", "constraint", "reward"


class StormUnsupportedError(BmdpError):
    """Storm cannot answer this query on this model (unbounded reachability without graph-preservation)."""


@dataclass(frozen=True, eq=False)
class CrossCheck:
    """The values the native solver and Storm computed for the same query, and how far apart they are.

    Attributes
    ----------
    comparison : ``"unbounded"`` or ``"bounded k=<steps>"``, the query that was compared.
    steps : step bound of the compared query, ``None`` when unbounded.
    native_lower, native_upper : (n,) native values, nature minimising / maximising the probability.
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


def storm_reachability(
    model: IMDP,
    target: np.ndarray,
    *,
    constraint: np.ndarray | None = None,
    steps: int | None = None,
    maximize: bool = True,
    nature: str = "min",
    precision: float = DEFAULT_PRECISION,
    with_policy: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Storm's probability of ``constraint U target`` (``U<=steps`` if given) per state, and its policy.

    Parameters
    ----------
    target, constraint : (n,) bool masks; no constraint means plain eventually.
    steps : step bound, ``None`` for unbounded.
    maximize : the controller maximises (``Pmax``) or minimises (``Pmin``).
    nature : ``"min"`` or ``"max"``, how the intervals are resolved against the probability.
    precision : absolute stopping threshold of Storm's value iteration.
    with_policy : also extract Storm's scheduler.

    Returns
    -------
    values : (n,) float array.
    policy : (n,) local choice index per state (Storm's scheduler; 0 where Storm leaves it undefined,
        i.e. outside the constraint, where every choice attains the value 0). ``None`` when not asked for,
        for step-bounded queries (whose optimal policies depend on the step), and where Storm cannot
        extract one (``Pmax`` on interval models with end components).
    """
    solver = _StormQuery(model, target, constraint, steps, maximize, precision)
    return solver.solve(nature, with_policy=with_policy)


def storm_interval(
    model: IMDP,
    target: np.ndarray,
    *,
    constraint: np.ndarray | None = None,
    steps: int | None = None,
    maximize: bool = True,
    precision: float = DEFAULT_PRECISION,
    with_policy: bool = True,
    relative: bool = False,
    next_step: bool = False,
) -> tuple[tuple[np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray | None]]:
    """Both resolutions of :func:`storm_reachability` (nature ``"min"`` then ``"max"``) on one Storm model;
    ``relative``: Storm's relative stopping criterion; ``next_step``: ``X target`` instead of the until."""
    solver = _StormQuery(model, target, constraint, steps, maximize, precision, relative=relative,
                         next_step=next_step)
    return solver.solve("min", with_policy=with_policy), solver.solve("max", with_policy=with_policy)


def cross_check(
    model: IMDP,
    target: np.ndarray,
    *,
    constraint: np.ndarray | None = None,
    steps: int | None = None,
    maximize: bool = True,
    native: tuple[np.ndarray, np.ndarray] | None = None,
    fallback_steps: int = FALLBACK_STEPS,
    precision: float = DEFAULT_PRECISION,
    relative: bool = False,
    next_step: bool = False,
) -> CrossCheck:
    """Compare the native solver with Storm on the query, or on ``F<=fallback_steps`` where Storm cannot.

    ``precision`` and ``relative`` are Storm's stopping criterion; ``next_step`` compares ``X target``.

    The query itself is compared when it is step-bounded or the model is graph-preserving; otherwise the
    same query bounded to ``fallback_steps`` steps. ``native`` may pass the native (nature-min,
    nature-max) values of the query itself, which are then reused when the query itself is compared.
    """
    from .ivi import solve_interval

    compared = steps if steps is not None or model.is_graph_preserving or next_step else fallback_steps
    start = time.perf_counter()
    if native is None or compared != steps:
        low, high = solve_interval(model, target, constraint=constraint, steps=compared, maximize=maximize)
        native = (low.values, high.values)
    solved = time.perf_counter()
    (storm_low, _), (storm_high, _) = storm_interval(
        model, target, constraint=constraint, steps=compared, maximize=maximize, precision=precision, with_policy=False,
        relative=relative, next_step=next_step,
    )
    return CrossCheck(
        comparison="next" if next_step else "unbounded" if compared is None else f"bounded k={compared}",
        steps=compared,
        native_lower=np.asarray(native[0], dtype=float),
        native_upper=np.asarray(native[1], dtype=float),
        storm_lower=storm_low,
        storm_upper=storm_high,
        native_seconds=solved - start,
        storm_seconds=time.perf_counter() - solved,
    )


class _StormQuery:
    """One reachability query on one Storm model, solvable under either resolution of nature."""

    def __init__(self, model: IMDP, target, constraint, steps: int | None, maximize: bool, precision: float,
                 rewards: Rewards | None = None, *, relative: bool = False, next_step: bool = False):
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

    def solve(self, nature: str, *, with_policy: bool) -> tuple[np.ndarray, np.ndarray | None]:
        if nature not in ("min", "max"):
            raise ValueError(f"nature must be 'min' or 'max', not {nature!r}")
        robust = (nature == "min") == self.maximize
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


def storm_reward_interval(
    model: IMDP,
    rewards: Rewards,
    target: np.ndarray | None,
    *,
    steps: int | None = None,
    maximize: bool = True,
    precision: float = DEFAULT_PRECISION,
    with_policy: bool = True,
) -> tuple[tuple[np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray | None]]:
    """Storm's expected reward until ``target`` (``R[F target]``), or of ``steps`` steps (``R[C<=steps]``, then
    ``target`` is ignored), with nature minimising and then maximising the reward; values and policies as
    in :func:`storm_reachability`. Raises :class:`StormUnsupportedError` where Storm refuses the query
    (zero lower bounds; minimising rewards with end components)."""
    mask = np.zeros(model.num_states, dtype=bool) if target is None else np.asarray(target, dtype=bool)
    solver = _StormQuery(model, mask, None, steps, maximize, precision, rewards=rewards)
    return solver.solve("min", with_policy=with_policy), solver.solve("max", with_policy=with_policy)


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


def cross_check_reward(
    model: IMDP,
    rewards: Rewards,
    target: np.ndarray | None,
    *,
    steps: int | None = None,
    maximize: bool = True,
    native: tuple[np.ndarray, np.ndarray] | None = None,
    fallback_steps: int = FALLBACK_STEPS,
    precision: float = DEFAULT_PRECISION,
) -> CrossCheck:
    """Compare native and Storm expected rewards: ``R[F target]`` (``steps=None``) or ``R[C<=steps]``.

    Where Storm refuses ``R[F target]`` (zero lower bounds; or a minimised reward on a model with end
    components, which Storm does not support on interval models), the comparison is ``R[C<=fallback_steps]``
    on the model with the target states made absorbing and reward-free (:func:`absorbing_targets`): the
    reward collected until the target or ``fallback_steps`` steps, which native and Storm compute alike.
    ``native`` may pass the native (nature-min, nature-max) values of the query itself.
    """
    from .rewards import solve_reward_interval

    start = time.perf_counter()
    if steps is not None or model.is_graph_preserving:
        try:
            (storm_low, _), (storm_high, _) = storm_reward_interval(
                model, rewards, target, steps=steps, maximize=maximize, precision=precision, with_policy=False
            )
        except StormUnsupportedError:
            if steps is not None:
                raise
        else:
            solved = time.perf_counter()
            if native is None:
                low, high = solve_reward_interval(model, rewards, target, steps=steps, maximize=maximize)
                native = (low.values, high.values)
            return CrossCheck(
                comparison="unbounded" if steps is None else f"bounded k={steps}",
                steps=steps,
                native_lower=np.asarray(native[0], dtype=float),
                native_upper=np.asarray(native[1], dtype=float),
                storm_lower=storm_low,
                storm_upper=storm_high,
                native_seconds=time.perf_counter() - solved,
                storm_seconds=solved - start,
            )
    absorbed, absorbed_rewards = absorbing_targets(model, rewards, target)
    start = time.perf_counter()
    low, high = solve_reward_interval(absorbed, absorbed_rewards, target, steps=fallback_steps, maximize=maximize)
    solved = time.perf_counter()
    (storm_low, _), (storm_high, _) = storm_reward_interval(
        absorbed, absorbed_rewards, None, steps=fallback_steps, maximize=maximize, precision=precision, with_policy=False
    )
    return CrossCheck(
        comparison=f"bounded k={fallback_steps}",
        steps=fallback_steps,
        native_lower=low.values,
        native_upper=high.values,
        storm_lower=storm_low,
        storm_upper=storm_high,
        native_seconds=solved - start,
        storm_seconds=time.perf_counter() - solved,
    )
