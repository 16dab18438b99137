"""Planning on an abstraction: the product of its interval MDP with the DFA of a co-safe LTL task, the
pessimistic and optimistic policies, their value ranges, and the policy file.

* The **pessimistic** policy maximises the probability of acceptance when nature minimises it (the
  robust policy of the paper); the **optimistic** policy maximises it when nature maximises it.
* A policy's **value range** at a state is ``[lower, upper]``: the probability of acceptance of that
  fixed policy when nature minimises / maximises it. The pessimistic policy's lower value is the
  optimal pessimistic value, its upper value comes from evaluating the fixed policy with nature
  maximising (the product restricted to the chosen choice at every state, solved again).
* **Precision.** Every end of a range is a sound bound. A lower end is value iteration from below
  (:class:`~bmdp_mc.solvers.IVI` with ``certify="below"``), always below the exact
  value; for the pessimistic policy its distance to it is certified by the raised lower vector or the
  greedy pair's exact value (a sparse LU factorisation, tried on slowly mixing or small products:
  :data:`~bmdp_mc.solvers.ivi.PAIR_MIN_SWEEPS`), for the optimistic one not (``certify="lower"``). An upper end is the upper
  end of a bracket certified to 1e-6 relative by the solver's optimistic try or interval iteration
  (within :data:`UPPER_ITERATIONS`; past them, the bracket reached so far). :attr:`Plan.errors` gives
  the certified widths at the start (``inf`` for a lower end without certificate). Certifying the lower
  ends by interval iteration would cost thousands of sweeps on the warehouse abstractions, whose slowly
  mixing retry loops keep the upper iterate far above the value long after the lower one has settled
  (see ``docs/checking.md``).
* The **start** point (default: the workspace's) gives its triangle ``q0`` and the initial product
  state ``(q0, delta(z0, L(q0)))``.

The DFA reads the region of each triangle entered (:mod:`bmdp_mc.region_automaton`: letter ``0`` is "no
region", letter ``k`` is region ``k - 1`` of the workspace).

The policy file (``Plan.save`` / :func:`load_policy`) is an ``.npz`` archive of plain arrays read
with ``allow_pickle=False``: the format string :data:`POLICY_FORMAT`, a JSON ``meta`` member (spec,
region names, abstraction digest, start, initial product state, timings, value ranges) and per
product state its (triangle, DFA state), the chosen local choice of both policies (-1 at absorbing
states) and their lower/upper values, plus the DFA's successor table over the letters. Members that
compress are deflated (:func:`~bmdp_mc.npzfile.write_archive`; ``np.load`` reads either way).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .abstraction.start import start_model
from .errors import BmdpError, ResourceError
from .imdp import IMDP
from .npzfile import read_members, typed_meta, write_archive
from .product import Product, build_product
from .region_automaton import region_automaton
from .solvers import IVI, Nature, Problem, Solution, selects_compiled, solve

if TYPE_CHECKING:
    from .abstraction import Abstraction

__all__ = [
    "Plan",
    "PolicyRange",
    "HybridPolicy",
    "PolicyFileError",
    "POLICY_FORMAT",
    "POLICIES",
    "BOUNDED_STEPS",
    "UPPER_ITERATIONS",
    "plan",
    "load_policy",
    "evaluate_policy",
    "restrict",
    "abstraction_digest",
    "PLAN_BYTES_PER_TRANSITION",
    "COMPILED_PLAN_BYTES_PER_TRANSITION",
    "PRODUCT_BYTES_PER_TRANSITION",
    "PLAN_FIXED_BYTES",
    "plan_bytes_per_transition",
    "plan_bytes",
]

#: Format identifier and version of policy files.
POLICY_FORMAT = "bmdp_mc-policy/1"
#: Step bound of the reported step-bounded lower value (abstract steps: hand-overs between triangles).
BOUNDED_STEPS = 1000
#: Iterations allowed to certify an upper end (the solver's optimistic try included). Past them the upper end
#: is the certified one reached so far, with its wider error in :attr:`Plan.errors`: where nature can keep a
#: fixed policy in a loop that it could also leave (an end component the solver's candidates do not
#: resolve), the bracket stalls, and iterating on costs time without changing what is certified.
UPPER_ITERATIONS = 1000
#: The two policies a plan holds.
POLICIES: tuple[str, ...] = ("pessimistic", "optimistic")
#: Peak memory of a plan per transition of its product: the product, the qualitative analysis and the
#: solvers' sorted copies of the branches, with the numpy paths (216 bytes traced on the warehouse's phiS,
#: rounded up for the process's own) ...
PLAN_BYTES_PER_TRANSITION = 300
#: ... and with the compiled kernels (121 bytes traced on the warehouse's products; peak resident memory above
#: the loaded abstraction: 114 and 115 bytes on the 100 x 100 warehouse's phiS and phiG products, 50 and 100
#: million transitions) ...
COMPILED_PLAN_BYTES_PER_TRANSITION = 125
#: ... plus what a plan allocates whatever its size (0.4 MB traced beyond the per-transition bytes on a
#: product of 14,098 transitions) ...
PLAN_FIXED_BYTES = 1 << 20
#: ... and of building the product alone (measured 55 to 60 bytes).
PRODUCT_BYTES_PER_TRANSITION = 64


class PolicyFileError(BmdpError):
    """A policy file is unreadable, of another format version, corrupt, or made for another abstraction."""


@dataclass(frozen=True, eq=False)
class PolicyRange:
    """A memoryless product policy and its value range.

    ``choice[s]``: local choice index at product state ``s`` (-1 at absorbing states); ``lower`` and
    ``upper``: (n_p,) probability of acceptance with nature minimising / maximising; ``bounded``
    (pessimistic policy of a fresh plan only): the lower bound of acceptance within
    :data:`BOUNDED_STEPS` abstract steps.
    """

    choice: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    bounded: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class HybridPolicy:
    """What a closed-loop run needs: product states as (triangle, DFA state) pairs, the chosen
    choice of each policy, and the DFA over the region letters (see the module docstring)."""

    spec: str
    region_names: tuple[str, ...]
    digest: str
    model_state: np.ndarray
    dfa_state: np.ndarray
    dfa_table: np.ndarray
    dfa_initial: int
    accepting: np.ndarray
    rejecting: np.ndarray
    initial: int
    start: tuple[float, float]
    policies: dict[str, PolicyRange]
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def num_dfa_states(self) -> int:
        """Number of DFA states."""
        return int(self.dfa_table.shape[0])

    def value_range(self, which: str) -> dict[str, float]:
        """``{"lower", "upper"}`` of policy ``which`` at the initial product state."""
        r = self.policy(which)
        return {"lower": float(r.lower[self.initial]), "upper": float(r.upper[self.initial])}

    def policy(self, which: str) -> PolicyRange:
        """The :class:`PolicyRange` named ``which`` (``pessimistic`` or ``optimistic``)."""
        if which not in self.policies:
            raise BmdpError(f"unknown policy {which!r}; choose one of {', '.join(POLICIES)}")
        return self.policies[which]

    def dense(self, values: np.ndarray, num_triangles: int, fill: float | int = -1) -> np.ndarray:
        """(num_triangles, Z) table of a per-product-state array; ``fill`` where a pair was not built."""
        out = np.full((num_triangles, self.num_dfa_states), fill, dtype=np.asarray(values).dtype)
        keep = self.model_state < num_triangles
        out[self.model_state[keep], self.dfa_state[keep]] = np.asarray(values)[keep]
        return out

    def save(self, path: str | Path) -> None:
        """Write the policy file (see the module docstring)."""
        meta = {
            "spec": self.spec,
            "region_names": list(self.region_names),
            "digest": self.digest,
            "dfa_initial": self.dfa_initial,
            "initial": self.initial,
            "start": list(self.start),
            "seconds": self.seconds,
            "value_ranges": {w: self.value_range(w) for w in self.policies},
        }
        arrays = {
            "model_state": self.model_state,
            "dfa_state": self.dfa_state,
            "dfa_table": self.dfa_table,
            "accepting": self.accepting,
            "rejecting": self.rejecting,
        }
        for w, r in self.policies.items():
            arrays.update({f"{w}_choice": r.choice, f"{w}_lower": r.lower, f"{w}_upper": r.upper})
        with open(path, "wb") as f:
            write_archive(f, fmt=POLICY_FORMAT, meta=meta, arrays=arrays)


@dataclass(frozen=True, eq=False)
class Plan:
    """The result of :func:`plan`: the DFA, the product, both policies with their value ranges at the
    start, and timings ``seconds`` = {dfa, product, solve, evaluate, total} (``solve``: both optimal
    policies; ``evaluate``: the fixed-policy evaluations that give the other end of each range).
    ``errors``: ``{policy: {"lower", "upper"}}``, the certified distance of each end at the start to the
    exact value (see the module docstring)."""

    spec: str
    abstraction: "Abstraction"
    dfa: Any
    product: Product
    hybrid: HybridPolicy
    start: tuple[float, float]
    start_triangle: int
    seconds: dict[str, float]
    errors: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def pessimistic(self) -> dict[str, float]:
        """``{"lower", "upper"}`` of the pessimistic policy at the start."""
        return self.hybrid.value_range("pessimistic")

    @property
    def optimistic(self) -> dict[str, float]:
        """``{"lower", "upper"}`` of the optimistic policy at the start."""
        return self.hybrid.value_range("optimistic")

    @property
    def bounded(self) -> dict[str, float]:
        """``{"steps", "lower"}``: the pessimistic policy's lower bound on accepting within ``steps``
        abstract steps (a lower bound of 1 reached only by retrying forever shows here as less)."""
        r = self.hybrid.policy("pessimistic")
        value = float(r.bounded[self.hybrid.initial]) if r.bounded is not None else None
        return {"steps": BOUNDED_STEPS, "lower": value}

    @property
    def policy_seconds(self) -> float:
        """dfa + product + solve: the time to compute the pessimistic and optimistic policies."""
        return self.seconds["dfa"] + self.seconds["product"] + self.seconds["solve"]

    def save(self, path: str | Path) -> None:
        """Write the policy file."""
        self.hybrid.save(path)

    @property
    def warnings(self) -> list[str]:
        """What the value ranges at the start say about the policies, when they say the worst."""
        out = []
        if self.optimistic["upper"] == 0.0:
            out.append("the task cannot be satisfied from the start: its optimistic value is 0")
        elif self.pessimistic["lower"] == 0.0:
            out.append(
                "the pessimistic value at the start is 0: nature can prevent acceptance, so every policy is "
                "pessimistically optimal there and the pessimistic policy is arbitrary; intervals this wide "
                "(e.g. a very small abstraction margin) carry little information for planning"
            )
        return out

    def to_json(self) -> dict[str, Any]:
        """The JSON summary printed by ``bmdp-mc plan --json``."""
        return {
            "spec": self.spec,
            "start": list(self.start),
            "start_triangle": self.start_triangle,
            "dfa_states": int(self.dfa.num_states),
            "product_states": int(self.product.num_states),
            "product_transitions": int(self.product.imdp.num_transitions),
            "pessimistic": self.pessimistic,
            "optimistic": self.optimistic,
            "bounded": self.bounded,
            "error_bound": {w: {end: (None if math.isinf(e) else e) for end, e in ends.items()}
                            for w, ends in self.errors.items()},
            "seconds": dict(self.seconds),
            "warnings": self.warnings,
        }


# ---------------------------------------------------------------------------------------- planning
def plan(abstraction: "Abstraction", spec: str, start: tuple[float, float] | None = None, *,
         kernels: str = "auto", evaluate: bool = True, max_memory: int | None = None) -> Plan:
    """Pessimistic and optimistic policies of the co-safe LTL ``spec`` over the abstraction's regions,
    from ``start`` (default: the workspace's start point). ``kernels`` is passed to the solver
    (:class:`bmdp_mc.solvers.IVI`). Without ``evaluate``, only the two optimal ends are computed (the
    pessimistic policy's lower and the optimistic policy's upper values); the other ends are NaN and
    ``bounded`` is None. With ``max_memory`` (bytes), a plan whose estimated peak memory exceeds it is
    refused (:class:`~bmdp_mc.errors.ResourceError`) before the product is built, or, where only the
    product's own size decides it, before the solves."""
    t0 = time.perf_counter()
    A = abstraction
    regions = tuple(A.triangulation.region_names)
    dfa, automaton = region_automaton(spec, regions)
    t1 = time.perf_counter()

    point = tuple(float(v) for v in (A.workspace.start if start is None else start))
    q0 = int(A.locate(np.array([point]))[0])
    if q0 < 0:
        raise BmdpError(f"start point ({point[0]:g}, {point[1]:g}) lies outside the free space")
    model = A.imdp if np.allclose(point, A.workspace.start, rtol=0, atol=0) else start_model(A, point)
    if max_memory is not None:
        most = automaton.live * model.num_transitions
        if most * PRODUCT_BYTES_PER_TRANSITION > max_memory:
            _refuse(spec, f"its product could have up to {most:,} transitions", most, max_memory, kernels)
    product = build_product(model, dfa)
    if max_memory is not None:
        _refuse(spec, f"its product has {product.num_states:,} states and {product.imdp.num_transitions:,} "
                f"transitions", product.imdp.num_transitions, max_memory, kernels)
    t2 = time.perf_counter()

    lower_target = product.accepting
    upper_target = lower_target | (product.model_state == A.unresolved)
    # lower ends from below (sound, see the module docstring), upper ends certified
    below, upper = IVI(kernels=kernels, certify="below"), IVI(kernels=kernels, max_iterations=UPPER_ITERATIONS)
    pessimistic, optimistic = Nature.PESSIMISTIC, Nature.OPTIMISTIC
    pess = solve(Problem.reach(product.imdp, lower_target, nature=pessimistic), below)
    opt = solve(Problem.reach(product.imdp, upper_target, nature=optimistic), upper)
    pess_policy, opt_policy = pess.policy, opt.policy
    t3 = time.perf_counter()
    s0 = int(product.initial)
    if evaluate:
        pess_chain = restrict(product.imdp, pess_policy)
        pess_upper = solve(Problem.reach(pess_chain, upper_target, nature=optimistic), upper)
        # the optimistic policy's worst case (it counts on nature's help; not meant to be executed): a sound
        # lower bound, not certified (its values are tiny and slowly rising, the pair's factorisation costs a
        # second)
        opt_lower = solve(Problem.reach(restrict(product.imdp, opt_policy), lower_target, nature=pessimistic),
                          IVI(kernels=kernels, certify="lower"))
        # from below until settled: a sound lower bound of the bounded value (the exact one needs every one of
        # the steps, some 600 sweeps on the warehouse products, where it is settled to 1e-10 after about 300)
        bounded = solve(Problem.reach(pess_chain, lower_target, steps=BOUNDED_STEPS, nature=pessimistic),
                        below).values
        other = {"pessimistic": pess_upper.above, "optimistic": opt_lower.below}
        other_errors = {"pessimistic": _width(pess_upper, s0), "optimistic": _width(opt_lower, s0)}
    else:
        bounded, unknown = None, np.full(product.num_states, np.nan)
        other = {"pessimistic": unknown, "optimistic": unknown}
        other_errors = {"pessimistic": math.nan, "optimistic": math.nan}
    t4 = time.perf_counter()

    absorbing = product.absorbing
    policies = {
        "pessimistic": PolicyRange(np.where(absorbing, -1, pess_policy), pess.below, other["pessimistic"], bounded),
        "optimistic": PolicyRange(np.where(absorbing, -1, opt_policy), other["optimistic"], opt.above),
    }
    errors = {"pessimistic": {"lower": _width(pess, s0), "upper": other_errors["pessimistic"]},
              "optimistic": {"lower": other_errors["optimistic"], "upper": _width(opt, s0)}}
    seconds = {"dfa": t1 - t0, "product": t2 - t1, "solve": t3 - t2, "evaluate": t4 - t3}
    hybrid = HybridPolicy(
        spec=spec,
        region_names=regions,
        digest=abstraction_digest(A),
        model_state=product.model_state,
        dfa_state=product.dfa_state,
        dfa_table=automaton.table,
        dfa_initial=automaton.initial,
        accepting=automaton.accepting,
        rejecting=automaton.rejecting,
        initial=int(product.initial),
        start=point,
        policies=policies,
    )
    seconds["total"] = time.perf_counter() - t0
    hybrid.seconds.update(seconds)
    return Plan(spec, A, dfa, product, hybrid, point, q0, seconds, errors)


def plan_bytes_per_transition(kernels: str, transitions: int) -> int:
    """A plan's peak memory per product transition, for a product of ``transitions`` solved with ``kernels``
    (as :func:`plan` takes it)."""
    return COMPILED_PLAN_BYTES_PER_TRANSITION if selects_compiled(kernels, transitions) else PLAN_BYTES_PER_TRANSITION


def plan_bytes(kernels: str, transitions: int) -> int:
    """A plan's estimated peak memory in bytes, for a product of ``transitions`` solved with ``kernels``: what
    the budget check takes."""
    return plan_bytes_per_transition(kernels, transitions) * transitions + PLAN_FIXED_BYTES


def _refuse(spec: str, size: str, transitions: int, max_memory: int, kernels: str) -> None:
    """Raise :class:`~bmdp_mc.errors.ResourceError` if planning a product of ``transitions`` transitions
    with ``kernels`` would exceed ``max_memory`` bytes."""
    need = plan_bytes(kernels, transitions)
    if need > max_memory:
        raise ResourceError(
            f"refusing to plan {spec!r}: {size}, and planning would need about {need / 2**30:.1f} GiB of memory, "
            f"more than the memory budget of {max_memory / 2**30:.1f} GiB; raise the budget with --max-memory "
            f"(e.g. --max-memory {math.ceil(need / 2**30)}G), or plan on an abstraction with fewer triangles"
        )


def _width(solution: Solution, state: int) -> float:
    """The certified bracket's width at ``state`` (the distance of either end to the exact value); ``inf``
    where only the lower end is certified."""
    if solution.error_at(state) == math.inf:
        return math.inf
    return float(solution.above[state] - solution.below[state])


def restrict(model: IMDP, policy: np.ndarray) -> IMDP:
    """The interval Markov chain (one choice per state) of ``model`` under the local choice ``policy``."""
    policy = np.asarray(policy, dtype=np.int64)
    k = np.diff(model.choice_offsets)
    if policy.shape != (model.num_states,) or np.any((policy < 0) | (policy >= k)):
        raise ValueError("policy must give a valid local choice index for every state")
    choices = model.choice_offsets[:-1] + policy
    blen = np.diff(model.branch_offsets)[choices]
    offsets = np.concatenate([[0], np.cumsum(blen)])
    branches = np.repeat(model.branch_offsets[choices] - offsets[:-1], blen) + np.arange(offsets[-1])
    return IMDP(
        choice_offsets=np.arange(model.num_states + 1),
        branch_offsets=offsets,
        successors=model.successors[branches],
        lower=model.lower[branches],
        upper=model.upper[branches],
        action_names=model.action_names,
        choice_actions=model.choice_actions[choices],
        labels=model.labels,
        initial=model.initial,
    )


def evaluate_policy(model: IMDP, policy: np.ndarray, target: np.ndarray, *, nature: str,
                    kernels: str = "auto", certify: str = "both") -> np.ndarray:
    """(n,) probability of reaching ``target`` under the fixed local choice ``policy``, nature
    minimising (``"min"``) or maximising (``"max"``); ``certify`` as in :class:`~bmdp_mc.solvers.IVI`
    (``"below"``: a sound lower bound)."""
    problem = Problem.reach(restrict(model, policy), target, nature=Nature(nature))
    return solve(problem, IVI(kernels=kernels, certify=certify)).values


_DIGESTS: "weakref.WeakKeyDictionary[Any, str]" = weakref.WeakKeyDictionary()


def abstraction_digest(abstraction: "Abstraction") -> str:
    """SHA-256 hex digest of an abstraction: workspace digest, build options, IMDP and controllers."""
    if abstraction in _DIGESTS:
        return _DIGESTS[abstraction]
    A, m = abstraction, abstraction.imdp
    h = hashlib.sha256()
    h.update(A.workspace.digest().encode())
    h.update(json.dumps({k: v for k, v in A.options.items()}, sort_keys=True).encode())
    for arr in (m.choice_offsets, m.branch_offsets, m.successors, m.lower, m.upper, A.policy, A.nodes):
        h.update(np.ascontiguousarray(arr).tobytes())
    _DIGESTS[abstraction] = h.hexdigest()
    return _DIGESTS[abstraction]


# ---------------------------------------------------------------------------------------- policy file
_POLICY_ARRAYS = {
    "model_state": np.int64,
    "dfa_state": np.int64,
    "dfa_table": np.int64,
    "accepting": np.bool_,
    "rejecting": np.bool_,
    **{f"{w}_{k}": (np.int64 if k == "choice" else np.float64) for w in POLICIES for k in ("choice", "lower", "upper")},
}


def load_policy(path: str | Path, abstraction: "Abstraction | None" = None) -> HybridPolicy:
    """Read a policy file; with ``abstraction``, check that the file was made for it."""
    members = read_members(path, fmt=POLICY_FORMAT, kind="a policy file", error=PolicyFileError)
    try:
        policy = _decode_policy(members)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise PolicyFileError(f"{path}: corrupt policy file ({exc})") from None
    if abstraction is not None:
        digest = abstraction_digest(abstraction)
        if digest != policy.digest:
            raise PolicyFileError(
                f"{path}: made for another abstraction (digest {policy.digest[:12]}, this one {digest[:12]}); "
                "plan again with this abstraction"
            )
    return policy


def _decode_policy(members: dict[str, np.ndarray]) -> HybridPolicy:
    meta = typed_meta(members, _POLICY_ARRAYS)
    n = len(members["model_state"])
    table = members["dfa_table"]
    z = table.shape[0] if table.ndim == 2 else -1
    checks = [
        (members["dfa_state"].shape == (n,), "dfa states"),
        (table.ndim == 2 and table.shape[1] == len(meta["region_names"]) + 1, "DFA table"),
        (members["accepting"].shape == (z,) and members["rejecting"].shape == (z,), "DFA state masks"),
        (0 <= int(meta["initial"]) < n, "initial product state"),
        (all(members[f"{w}_{k}"].shape == (n,) for w in POLICIES for k in ("choice", "lower", "upper")), "policies"),
        (n == 0 or (members["dfa_state"].max() < z and table.max() < z and table.min() >= 0), "DFA state indices"),
    ]
    for ok, what in checks:
        if not ok:
            raise ValueError(f"inconsistent {what}")
    policies = {
        w: PolicyRange(members[f"{w}_choice"], members[f"{w}_lower"], members[f"{w}_upper"]) for w in POLICIES
    }
    return HybridPolicy(
        spec=str(meta["spec"]),
        region_names=tuple(meta["region_names"]),
        digest=str(meta["digest"]),
        model_state=members["model_state"],
        dfa_state=members["dfa_state"],
        dfa_table=table,
        dfa_initial=int(meta["dfa_initial"]),
        accepting=members["accepting"],
        rejecting=members["rejecting"],
        initial=int(meta["initial"]),
        start=(float(meta["start"][0]), float(meta["start"][1])),
        policies=policies,
        seconds={k: float(v) for k, v in meta.get("seconds", {}).items()},
    )
