"""``check(path, prop)``: load a model file, solve a PRISM-syntax query, optionally cross-check with Storm.

The two numbers of every answer are the two resolutions of the intervals by nature: ``lower`` when nature
minimises the probability, ``upper`` when it maximises it (for ``Pmax`` these are Storm's ``ROBUST`` and
``COOPERATIVE``, for ``Pmin`` the other way round), each optimised by the controller as the query says.

Engines: ``native`` (:class:`bmdp_mc.solvers.IVI`), ``storm`` (:class:`bmdp_mc.solvers.Storm`) and ``both``,
which reports the native values plus the comparison made by :func:`bmdp_mc.solvers.compare`.

Expected-reward queries (``R{"r"}max=? [F phi]``, ``R...=? [C<=k]``) are solved and compared the same way; their
``lower``/``upper`` are the values with nature minimising / maximising the reward (``inf`` where the target
is not reached almost surely).

``Result.value`` is the single number a query asks for when it names nature's resolution (PRISM's
``Pmaxmin`` = ``lower`` of ``Pmax``, ``Pmaxmax`` = its ``upper``, ``Pminmax`` = ``upper`` of ``Pmin``,
``Pminmin`` = its ``lower``; the same for ``R``), and on models without nondeterminism (one choice per
state, e.g. interval DTMCs) where PRISM reads ``Pmax``/``Pmin`` as nature maximising / minimising. Both
``lower`` and ``upper`` are always computed.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter
from typing import TYPE_CHECKING, Callable, Mapping

import numpy as np

from .errors import BmdpError, ModelLoadError, NotCoSafeError, PropertyError
from .imdp import IMDP, Rewards
from .io.bmdp_tool import read_bmdp_tool
from .io.explicit import read_explicit
from .io.stormpy_models import read_drn, read_prism, read_prism_with_constants, read_umb
from .properties import Property, parse_property
from .props_file import PropsFile, read_props_file
from .solvers import DEFAULT_PRECISION, IVI, Controller, Problem, Storm, compare, solve_natures
from .state_formula import StateFormula, prism_formulas, tokenize
from .textfile import read_text

if TYPE_CHECKING:
    from .product import Product

__all__ = ["ENGINES", "AGREEMENT", "READERS", "Result", "Failure", "check", "check_model", "check_file", "load_model"]

#: Engines of :func:`check`.
ENGINES = ("native", "storm", "both")
#: Smallest tolerance of the native-vs-Storm comparison: the largest difference relative to the value
#: (absolute with ``relative=False``) that counts as agreement is ``max(AGREEMENT, 2 * precision)``.
AGREEMENT = 1e-6
#: Storm's relative stopping threshold in ``--engine both`` (1000 times below the default precision).
STORM_PRECISION = 1e-9
#: File extension -> reader of every format :func:`load_model` knows.
READERS: dict[str, Callable[[str | os.PathLike], IMDP]] = {
    ".prism": read_prism,
    ".nm": read_prism,
    ".pm": read_prism,
    ".drn": read_drn,
    ".umb": read_umb,
    ".tra": read_explicit,
    ".bmdp": read_bmdp_tool,
}


@dataclass(frozen=True, eq=False)
class Result:
    """The answer of :func:`check`.

    Attributes
    ----------
    property : the parsed query.
    engine : ``"native"``, ``"storm"`` or ``"both"``.
    lower, upper : value at the initial state with nature minimising / maximising the probability.
    lower_values, upper_values : (n,) the same over all states.
    lower_policy, upper_policy : (n,) controller's local choice index per state attaining the value;
        ``None`` for Storm on step-bounded queries (their optimal policies depend on the step).
    states, choices, transitions : size of the model solved.
    initial : its initial state.
    seconds : wall-clock times: ``load``, ``solve`` (native), ``storm`` (build and solve), ``total``, and
        ``solve_compared`` when ``both`` solved a bounded query natively for the comparison.
    converged : whether the native solver's certified bracket met the precision (``None`` for Storm alone).
    error_bound : the certified bound on ``|reported - exact|`` of ``lower`` and ``upper`` (the larger of the two;
        0 where they are decided exactly; ``None`` for Storm alone, whose value iteration certifies nothing).
    precision, relative : the precision asked for: ``error_bound <= precision * value`` when ``relative``
        (the default, 1e-6), else ``error_bound <= precision``, whenever ``converged``.
    storm_lower, storm_upper : (``both``) Storm's values at the initial state for the compared query.
    max_abs_diff : (``both``) largest native-vs-Storm difference over all states and both resolutions.
    max_rel_diff : (``both``) the same relative to the larger of the two values (0 where both are equal).
    agreement : (``both``) the tolerance of the comparison, relative (or absolute with ``relative=False``).
    comparison : (``both``) ``"unbounded"`` or ``"bounded k=<steps>"``, the query compared with Storm.
    model : the interval MDP that was solved.
    value : the one number the query asks for, when it determines nature's resolution (see the module
        docstring) or ``lower == upper``, else ``None``.
    product : (LTL queries) the product of the model with the formula's DFA, which is ``model``; its
        ``policy_table`` maps the policies back to ``(model state, DFA state) -> action``. ``None`` otherwise.
    satisfied : (bound queries ``P>=p [...]``) whether the bound holds at the initial state.
    satisfying : (bound queries) (n,) bool mask of the states where it holds.
    certain : (bound queries) the initial state's value is farther from ``p`` than its certified error (so
        ``satisfied`` cannot be an artefact of the precision); ``False`` also for Storm alone.
    """

    property: Property
    engine: str
    lower: float
    upper: float
    lower_values: np.ndarray
    upper_values: np.ndarray
    lower_policy: np.ndarray | None
    upper_policy: np.ndarray | None
    states: int
    choices: int
    transitions: int
    initial: int
    seconds: dict[str, float] = field(default_factory=dict)
    converged: bool | None = None
    error_bound: float | None = None
    precision: float = 1e-6
    relative: bool = True
    storm_lower: float | None = None
    storm_upper: float | None = None
    max_abs_diff: float | None = None
    max_rel_diff: float | None = None
    agreement: float | None = None
    comparison: str | None = None
    model: IMDP | None = field(default=None, repr=False)
    product: Product | None = field(default=None, repr=False)
    value: float | None = None
    satisfied: bool | None = None
    satisfying: np.ndarray | None = field(default=None, repr=False)
    certain: bool | None = None

    @property
    def name(self) -> str | None:
        """The property's name in its properties file (``None`` when unnamed)."""
        return self.property.name

    @property
    def agrees(self) -> bool | None:
        """Whether the Storm cross-check agreed within :attr:`agreement`, relative to the values (absolute
        with ``relative=False``); ``None`` without a cross-check."""
        if self.max_abs_diff is None:
            return None
        tolerance = self.agreement if self.agreement is not None else AGREEMENT
        diff = self.max_rel_diff if self.relative and self.max_rel_diff is not None else self.max_abs_diff
        return bool(diff <= tolerance)

    def to_json(self) -> dict:
        """The scalar fields as a JSON-ready dict (no per-state arrays)."""
        out = {
            "property": self.property.text,
            "engine": self.engine,
            "lower": self.lower,
            "upper": self.upper,
            "states": self.states,
            "choices": self.choices,
            "transitions": self.transitions,
            "initial": self.initial,
            "converged": self.converged,
            "error_bound": self.error_bound,
            "precision": self.precision,
            "precision_mode": "relative" if self.relative else "absolute",
            "seconds": dict(self.seconds),
            "value": self.value,
        }
        if self.property.name is not None:
            out["name"] = self.property.name
        if self.comparison is not None:
            out.update(
                storm_lower=self.storm_lower,
                storm_upper=self.storm_upper,
                max_abs_diff=self.max_abs_diff,
                max_rel_diff=self.max_rel_diff,
                agreement_tolerance=self.agreement,
                agreement_mode="relative" if self.relative else "absolute",
                comparison=self.comparison,
                agrees=self.agrees,
            )
        if self.property.bound is not None:
            out.update(satisfied=self.satisfied, certain=self.certain,
                       satisfying_states=np.flatnonzero(self.satisfying).tolist())
        if self.product is not None:
            out.update(dfa_states=self.product.dfa.num_states, product_states=self.product.num_states)
        return out


@dataclass(frozen=True)
class Failure:
    """A query of a properties file that could not be checked (:func:`check_file` with ``keep_going``):
    the query, the ``line`` it starts on and the error's ``message``, which names the file and line."""

    property: Property
    line: int
    message: str

    def to_json(self) -> dict:
        """The query, its line and the error as a JSON-ready dict."""
        out: dict = {"property": self.property.text, "line": self.line, "error": self.message}
        if self.property.name is not None:
            out["name"] = self.property.name
        return out


def load_model(path: str | os.PathLike, constants: Mapping[str, object] | None = None) -> IMDP:
    """Read a model file, the format chosen by its extension (see :data:`READERS`); ``constants`` define
    the undefined constants of a PRISM-language model."""
    return _load(path, constants)[0]


def _load(path: str | os.PathLike, constants: Mapping[str, object] | None) -> tuple[IMDP, dict[str, object]]:
    """The model and the values of its constants (PRISM-language files; empty for the other formats)."""
    path = Path(path)
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        known = ", ".join(sorted(READERS))
        raise ModelLoadError(f"{path}: unsupported format {path.suffix or '(no extension)'!r}; supported extensions: {known}")
    if not path.exists():
        raise ModelLoadError(f"{path}: no such file")
    if reader is read_prism:
        model, values = read_prism_with_constants(path, constants)
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelLoadError(f"{path}: cannot read: {exc}") from None
        try:
            formulas = prism_formulas(text)
        except PropertyError as exc:
            raise ModelLoadError(f"{path}: {exc}") from None
        return model, {**values, **formulas}
    return reader(path), {}


def check(
    model: str | os.PathLike | IMDP,
    prop: str | Property,
    *,
    engine: str = "native",
    constants: Mapping[str, object] | None = None,
    precision: float | None = None,
    relative: bool | None = None,
) -> Result:
    """Check ``prop`` (PRISM syntax, e.g. ``Pmax=? [F "goal"]``) on a model file or an :class:`IMDP`.

    Parameters
    ----------
    model : path of a model file (see :func:`load_model`) or a model in memory.
    prop : the query, text or parsed.
    engine : ``"native"``, ``"storm"`` or ``"both"`` (native values, cross-checked with Storm).
    constants : values of the model's undefined constants and of constants in the query (``F<=k``).
    precision, relative : the certified precision of the native values: ``|value - exact| <= precision *
        exact`` (``relative``, the default, with precision 1e-6) or ``<= precision`` (``relative=False``).
    """
    start = perf_counter()
    imdp, known = (model, {}) if isinstance(model, IMDP) else _load(model, constants)
    load = 0.0 if imdp is model else perf_counter() - start
    if isinstance(prop, str):
        _check_constants(constants, known.keys(), _identifiers(prop))
    known = {**known, **(constants or {})}
    if isinstance(prop, str):
        prop = parse_property(prop, known)
    result = check_model(imdp, prop, engine=engine, constants=known, precision=precision, relative=relative)
    seconds = {**result.seconds, "load": load, "total": perf_counter() - start}
    return dataclasses.replace(result, seconds=seconds)


def check_file(
    model: str | os.PathLike | IMDP,
    props: str | os.PathLike,
    *,
    engine: str = "native",
    constants: Mapping[str, object] | None = None,
    precision: float | None = None,
    relative: bool | None = None,
    keep_going: bool = False,
) -> list[Result | Failure]:
    """Check every query of the PRISM properties file ``props`` on the model (loaded once), in file order
    (``precision``, ``relative`` as in :func:`check`).

    A file that does not parse is refused at once. A query that parses but cannot be checked (not
    co-safe, a label the model lacks, ...) raises its error, prefixed with the file and line; with
    ``keep_going``, as PRISM does, it becomes a :class:`Failure` in its place and the other queries are
    checked."""
    start = perf_counter()
    imdp, known = (model, {}) if isinstance(model, IMDP) else _load(model, constants)
    load = 0.0 if imdp is model else perf_counter() - start
    text = read_text(props, error=PropertyError, kind="a properties text file")
    _check_constants(constants, known.keys(), _identifiers(text))
    parsed = read_props_file(props, {**known, **(constants or {})})
    known = {**known, **(constants or {}), **parsed.constants, **parsed.formulas}
    labels = _file_labels(imdp, parsed, known)
    results: list[Result | Failure] = []
    for prop, line in zip(parsed.properties, parsed.lines):
        tick = perf_counter()
        try:
            result = check_model(imdp, prop, engine=engine, constants=known, labels=labels, precision=precision,
                                 relative=relative)
        except BmdpError as exc:
            exc.args = (f"{props}:{line}: {exc}",) + exc.args[1:]
            if not keep_going:
                raise
            results.append(Failure(prop, line, str(exc)))
            continue
        seconds = {**result.seconds, "load": load, "total": perf_counter() - tick}
        results.append(dataclasses.replace(result, seconds=seconds))
    return results


def _identifiers(text: str) -> set[str]:
    try:
        return {tok.text for tok in tokenize(text) if tok.kind == "id"}
    except PropertyError:
        return set()


def _check_constants(given: Mapping[str, object] | None, model_constants, used: set[str]) -> None:
    """A given constant that neither the model nor the properties mention is a typo: say so."""
    for name in given or {}:
        if name not in model_constants and name not in used:
            raise PropertyError(f"constant {name!r} is not used by the model or the properties")


def _file_labels(model: IMDP, parsed: PropsFile, constants: Mapping[str, object]) -> dict[str, np.ndarray]:
    labels: dict[str, np.ndarray] = {}
    for name, formula in parsed.labels.items():
        labels[name] = formula.states(model, constants, labels)
    return labels


def check_model(
    model: IMDP,
    prop: str | Property,
    *,
    engine: str = "native",
    constants: Mapping[str, object] | None = None,
    labels: Mapping[str, np.ndarray] | None = None,
    precision: float | None = None,
    relative: bool | None = None,
) -> Result:
    """Check ``prop`` on ``model`` with ``engine`` (see :func:`check`); ``seconds["load"]`` is 0.

    ``constants`` give values to the constants in the query (and PRISM formula definitions, as
    :class:`~bmdp_mc.state_formula.StateFormula`), ``labels`` extra labels (a properties file's) besides
    the model's; ``precision``, ``relative`` as in :func:`check`.
    """
    precision = DEFAULT_PRECISION if precision is None else float(precision)
    relative = True if relative is None else bool(relative)
    IVI(precision=precision)  # checks the precision before anything is loaded or parsed
    if engine not in ENGINES:
        raise BmdpError(f"unknown engine {engine!r}; choose one of {', '.join(ENGINES)}")
    constants = dict(constants or {})
    prop = parse_property(prop, constants) if isinstance(prop, str) else prop
    deterministic = bool(np.all(np.diff(model.choice_offsets) == 1))
    if prop.operator is None and not deterministic:
        raise PropertyError(
            f"{prop.text!r}: {prop.quantity}=? needs {prop.quantity}max or {prop.quantity}min on a model with "
            "nondeterminism (some state has several choices)"
        )
    start = perf_counter()
    if prop.quantity == "R":
        result = _check_reward(model, prop, engine, constants, labels or {}, precision, relative)
    else:
        result = _check_probability(model, prop, engine, constants, labels or {}, precision, relative)
    result.seconds["total"] = perf_counter() - start
    result = dataclasses.replace(result, value=_value(prop, result, deterministic))
    return _decide(prop, result) if prop.bound is not None else result


def _decide(prop: Property, result: Result) -> Result:
    """A bound query's answer: the states where the bound holds (on the robust value, see
    :mod:`bmdp_mc.properties`), whether it holds at the initial state, and whether that is certain (the
    threshold lies outside the certified error of the value)."""
    relation, p = prop.bound
    values = result.lower_values if prop.nature == "min" else result.upper_values
    holds = _RELATION[relation](values, p)
    value = float(values[result.initial])
    certain = result.error_bound is not None and abs(value - p) > result.error_bound
    return dataclasses.replace(result, satisfied=bool(holds[result.initial]), satisfying=holds, certain=certain)


_RELATION = {">=": np.greater_equal, ">": np.greater, "<=": np.less_equal, "<": np.less}


def _value(prop: Property, result: Result, deterministic: bool) -> float | None:
    nature = prop.nature
    if nature is None and deterministic and prop.operator is not None:
        nature = prop.operator  # interval DTMC: Pmax / Pmin mean nature maximises / minimises
    if nature is not None:
        return result.lower if nature == "min" else result.upper
    if result.lower == result.upper:
        return result.lower
    return None


def _check_probability(model: IMDP, prop: Property, engine: str, constants, labels, precision: float,
                       relative: bool) -> Result:
    solved, target, constraint, product, dual = _reachability_problem(model, prop, constants, labels)
    # the dual of G, W, R: 1 - P[the negated until], the controller's and nature's optimisation reversed
    controller = Controller.of(prop.maximize != dual)
    if prop.temporal == "X":
        problem = Problem.next(solved, target, controller=controller)
    else:
        problem = Problem.reach(solved, target, constraint=constraint, steps=prop.steps, controller=controller)
    native = IVI(precision=precision, relative=relative, complement=dual)
    seconds, extra, low, high = _solve(problem, engine, native)
    if engine == "both":
        storm = Storm(precision=1e-14, relative=False) if dual else Storm(precision=STORM_PRECISION, relative=True)
        compared = compare(problem, native, storm, given=(low[0], high[0]))
        extra.update(_comparison(compared, solved.initial, seconds, dual=dual))
        extra["agreement"] = max(AGREEMENT, 2 * precision)
    if dual:
        low, high = (1.0 - high[0], high[1]), (1.0 - low[0], low[1])
    result = _result(prop, engine, solved, low, high, seconds, product, extra)
    return dataclasses.replace(result, precision=precision, relative=relative)


def _check_reward(model: IMDP, prop: Property, engine: str, constants, labels, precision: float,
                  relative: bool) -> Result:
    rewards = _reward_structure(model, prop)
    target, product = None, None
    if prop.kind == "reward":
        target = _states(model, prop, prop.target_formula, constants, labels)
    elif prop.kind == "ltl_reward":
        product = _product(model, prop, labels, constants)
        model, target, rewards = product.imdp, product.accepting, _product_rewards(product, rewards)
    controller = Controller.of(prop.maximize)
    if prop.steps is None:
        problem = Problem.reward(model, rewards, target, controller=controller)
    else:
        problem = Problem.cumulative(model, rewards, prop.steps, target=target, controller=controller)
    seconds, extra, low, high = _solve(problem, engine, IVI())
    extra["error_bound"] = None  # expected rewards: value iteration with a stopping threshold, not certified
    if engine == "both":
        compared = compare(problem, given=(low[0], high[0]))
        extra.update(_comparison(compared, model.initial, seconds, reward=True))
        extra["agreement"] = max(AGREEMENT, 2 * precision)
    result = _result(prop, engine, model, low, high, seconds, product, extra)
    return dataclasses.replace(result, precision=precision, relative=relative)


def _solve(problem: Problem, engine: str, native: IVI) -> tuple[dict[str, float], dict, tuple, tuple]:
    """Both resolutions of nature of ``problem`` by the engine's solver: the timings (``storm`` or
    ``solve``), what the result reports of the solve (``converged``, ``error_bound`` at the initial state),
    and the (values, policy) pairs with nature pessimistic and optimistic."""
    storm = engine == "storm"
    tick = perf_counter()
    solutions = solve_natures(problem, Storm() if storm else native)
    seconds = {"load": 0.0, "storm" if storm else "solve": perf_counter() - tick}
    if storm:
        extra = {"error_bound": None}
    else:
        extra = {"converged": bool(all(s.converged for s in solutions)),
                 "error_bound": max(s.error_at(problem.model.initial) for s in solutions)}
    low, high = ((s.values, s.policy) for s in solutions)
    return seconds, extra, low, high


def _product_rewards(product: Product, rewards: Rewards) -> Rewards:
    """The model's rewards on the product: a product state and its choices reward what their model state and
    choices do; the absorbing (accepting and rejecting) product states reward nothing."""
    model, imdp = product.model, product.imdp
    state = None
    if rewards.state is not None:
        state = np.where(product.absorbing, 0.0, np.asarray(rewards.state, dtype=float)[product.model_state])
    action = None
    if rewards.action is not None:
        owner = imdp.choice_state
        local = np.arange(imdp.num_choices) - imdp.choice_offsets[owner]
        kept = ~product.absorbing[owner]
        source = model.choice_offsets[product.model_state[owner]] + local
        action = np.zeros(imdp.num_choices)
        action[kept] = np.asarray(rewards.action, dtype=float)[source[kept]]
    return Rewards(state=state, action=action)


def _reward_structure(model: IMDP, prop: Property):
    known = ", ".join(repr(name) for name in sorted(model.rewards)) or "none"
    if prop.reward is None:
        if len(model.rewards) != 1:
            raise PropertyError(
                f"{prop.text!r}: name the reward structure (R{{\"name\"}}...); the model has {len(model.rewards)}: {known}"
            )
        return next(iter(model.rewards.values()))
    if prop.reward not in model.rewards:
        raise PropertyError(f"{prop.text!r}: the model has no reward structure {prop.reward!r}; it has: {known}")
    return model.rewards[prop.reward]


def _comparison(compared, initial: int, seconds: dict[str, float], *, dual: bool = False,
                reward: bool = False) -> dict:
    """The cross-check's fields of :class:`Result`; with ``dual`` the compared values are those of the negated
    until, so the query's are one minus them (nature's resolutions swapped). Probabilities are compared
    relative to their size, however small; expected rewards (``reward``), which neither solver certifies,
    relative to ``max(|value|, 1e-3 * largest finite value)``, so that Storm's residual on a value of 0 is
    not a disagreement."""
    seconds["storm"] = compared.storm_seconds
    if compared.native_seconds:
        seconds["solve_compared"] = compared.native_seconds
    native, storm = (compared.native_lower, compared.native_upper), (compared.storm_lower, compared.storm_upper)
    if dual:
        native, storm = (1.0 - native[1], 1.0 - native[0]), (1.0 - storm[1], 1.0 - storm[0])
    floor = 1e-3 * _scale(*native, *storm) if reward else 0.0
    return dict(
        storm_lower=float(storm[0][initial]),
        storm_upper=float(storm[1][initial]),
        max_abs_diff=max(_diff(native[0], storm[0]), _diff(native[1], storm[1])),
        max_rel_diff=max(_diff(native[0], storm[0], True, floor), _diff(native[1], storm[1], True, floor)),
        comparison=compared.comparison,
    )


def _diff(a: np.ndarray, b: np.ndarray, relative: bool = False, floor: float = 0.0) -> float:
    """Largest ``|a - b|`` (relative: divided by ``max(|a|, |b|, floor)``) over the states; equal values
    (infinities too) differ by 0."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    same = a == b
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.abs(a - b)
        if relative:
            d = d / np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)
        return float(np.max(np.where(same, 0.0, d), initial=0.0))


def _scale(*arrays: np.ndarray) -> float:
    """The largest finite magnitude among the arrays (0 if none)."""
    finite = [np.abs(x[np.isfinite(x)]) for x in map(np.asarray, arrays)]
    return max((float(f.max()) for f in finite if len(f)), default=0.0)


def _result(prop, engine, solved: IMDP, low, high, seconds, product, extra) -> Result:
    (low_values, low_policy), (high_values, high_policy) = low, high
    return Result(
        property=prop,
        engine=engine,
        lower=float(low_values[solved.initial]),
        upper=float(high_values[solved.initial]),
        lower_values=low_values,
        upper_values=high_values,
        lower_policy=low_policy,
        upper_policy=high_policy,
        states=solved.num_states,
        choices=solved.num_choices,
        transitions=solved.num_transitions,
        initial=solved.initial,
        seconds=seconds,
        model=solved,
        product=product,
        **extra,
    )


def _reachability_problem(
    model: IMDP, prop: Property, constants: Mapping[str, object], labels: Mapping[str, np.ndarray]
) -> tuple[IMDP, np.ndarray, np.ndarray | None, Product | None, bool]:
    """The model to solve for ``prop``, its target mask, its constraint mask (``None``: plain eventually),
    the product it is (``None`` for reachability queries) and whether the query is the dual (one minus) of
    that until.

    Reachability queries are solved on ``model`` itself, their state formulas evaluated on its states;
    LTL path formulas on the product of ``model`` with the formula's DFA, whose target is the product's
    ``accept`` label. ``G phi`` is the dual of ``F !phi``, ``phi1 W phi2`` of ``!phi2 U (!phi1 & !phi2)``,
    ``phi1 R phi2`` of ``!phi1 U !phi2`` (bounded alike); ``X phi`` has target ``phi``.
    """
    if prop.kind == "ltl":
        product = _product(model, prop, labels, constants)
        return product.imdp, product.accepting, None, product, False
    right = _states(model, prop, prop.target_formula, constants, labels)
    left = None if prop.constraint_formula is None else _states(model, prop, prop.constraint_formula, constants, labels)
    if prop.temporal == "G":
        return model, ~right, None, None, True
    if prop.temporal == "W":
        return model, ~left & ~right, ~right, None, True
    if prop.temporal == "R":
        return model, ~right, ~left, None, True
    return model, right, left, None, False


def _product(model: IMDP, prop: Property, labels: Mapping[str, np.ndarray], constants=None) -> Product:
    """The product of ``model`` (with the properties file's labels the formula uses, and its state-formula
    atoms as labels named by their text) with the formula's DFA."""
    from .product import product_for_formula

    if prop.atoms:
        model = model.with_labels({name: _states(model, prop, formula, constants or {}, labels) for name, formula in prop.atoms})
    missing = [name for name in prop.labels if name not in model.labels and name in labels]
    base = model.with_labels({name: labels[name] for name in missing}) if missing else model
    from .ltl import parse

    try:
        formula = parse(prop.ltl_path, precedence="prism")
    except NotCoSafeError as exc:
        exc.args = (f"property {prop.text!r}: {exc} of {prop.ltl_path!r} (only co-safe LTL is checked)",)
        raise
    return product_for_formula(base, formula)


def _states(model: IMDP, prop: Property, formula: StateFormula, constants, labels) -> np.ndarray:
    try:
        return formula.states(model, constants, labels)
    except PropertyError as exc:
        raise PropertyError(f"{prop.text!r}: {exc}") from None
