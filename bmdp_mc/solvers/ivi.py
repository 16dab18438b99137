"""Interval value iteration: reachability and until on interval MDPs, exact with zero lower bounds.

The game
--------
The controller picks a choice at each state (maximising or minimising the probability), then nature
picks a distribution inside the choice's intervals (minimising or maximising it), at every visit.
Memoryless strategies suffice for both and nature's optimum is a vertex of the interval polytope,
found by O-maximisation (:mod:`bmdp_mc.solvers._bellman`).

Algorithm
---------
1. Qualitative precomputation (:mod:`bmdp_mc.solvers._graph`), by graph analysis that knows nature may
   give a ``[0, u]`` successor no mass: the states of value > 0 (a positive attractor of the target)
   and of value 1 (almost-sure reachability: the greatest ``Y`` whose attractor, using only choices that
   keep nature inside ``Y``, is ``Y``). Both are exact; nothing is clamped.
2. The optimistic try (the optimistic step of Hartmanns and Kaminski's optimistic value iteration):
   value iteration from below alone, for at most :data:`OPTIMISTIC_SWEEPS` sweeps (the candidates tried
   after the first number and again after the second), until no value changes
   by more than :data:`BELOW_CHANGE` times the precision in a sweep (times the largest value when the
   precision is relative; where nature maximises, the compiled kernels keep nature's stored orders for up
   to :data:`~bmdp_mc.solvers._kernels.LAZY_SWEEPS` sweeps in a row while the values still move by more than
   :data:`~bmdp_mc.solvers._kernels.LAZY_CHANGE`, which keeps them below the value, and the iteration stops
   only after a sweep of the exact operator); then upper
   candidates within the precision above it, each accepted only if
   ``T(U) <= U`` (:mod:`bmdp_mc.solvers._certify`): the lower vector raised by 1e-3 to 1 times the
   precision (if the threshold was met), then the exact value of the greedy (controller, nature) pair from one sparse LU
   factorisation, raised by a multiple of the pair's expected time in the free states. Such a ``U`` is
   above the least fixed point of the Bellman operator ``T``, which is the value (Knaster-Tarski; end
   components or not), so the bracket is certified without iterating from above; the reported value is
   then the lower end. Not tried for a ``complement`` precision, nor below
   :data:`OPTIMISTIC_MIN_PRECISION`.
3. Otherwise interval iteration (:func:`_interval_iteration`): a lower vector from 0 again (1 on the value-1
   states) and an upper vector from 1, ``x(s) <- opt_c O-opt_c(x)`` on both, Gauss-Seidel in the compiled
   kernels (each new value used at once; from 20,000 free states in two blocks in parallel threads, each
   block reading the other's values of the previous sweep), Jacobi in the numpy path. The lower iterates
   rise to the least fixed point; the upper ones start at a vector ``U`` with ``T(U) <= U`` and keep that
   property, so they stay above it. Nature's sorted order of each choice's successors is kept between sweeps
   (one order per vector) and re-sorted only where it changed. It stops when every state's bracket is within the
   precision, ``above - below <= 2 * precision * below`` (relative, the default: 1e-6) or ``<= 2 *
   precision`` (absolute); the reported value is the midpoint, so ``error_bound`` (half the widest
   bracket) is a proven bound. Where end components stall the upper vector, certified candidates
   replace it (extrapolated lower values made constant on strongly connected stalled sets; deflation of
   end components to their best exit), each accepted only if ``T(candidate) <= candidate``; without end
   components the lower vector may be raised to an extrapolated candidate with ``T(candidate) >=
   candidate``. If both ends stop moving without meeting, the solve ends unconverged with the honest
   bracket.

   With ``certify="below"`` only the lower vector is iterated (:func:`_iterate_below`), to the same
   change threshold as the optimistic try but without a limit: it is a sound lower bound whenever it
   stops. Its upper end is certified only if one of the same candidates passes (the pair's at any
   width), else it is left at 1 and ``error_bound`` is ``inf``; ``certify="lower"`` tries none (the pair's
   factorisation costs about a second on the warehouse products). The planning code uses these for the
   lower ends of its value ranges, where a sound lower bound is what is reported and certifying the upper end can cost thousands
   of sweeps (slowly mixing retry loops, see ``docs/checking.md``).
4. Policy extraction that attains the value, from the choice values at the lower end (which rose to the
   value from below): on value-1 states the almost-sure witness choices; on the
   others, for a maximising controller, among the choices within a relative ``eps`` of the best (values
   of fine abstractions can be far below any absolute tolerance), a positive
   attractor toward the value-1 states (nature minimising: choices where nature cannot avoid progress;
   nature maximising: choices where some distribution optimal for nature makes progress), so that the
   chosen choices cannot loop forever inside a set of equal values. A minimising controller's greedy
   choice already attains the value (its value is the least fixed point of its own operator, below any
   fixed point); on its value-0 states it takes a choice where nature cannot make progress.

Step-bounded ``F<=k`` / ``U<=k``: exactly ``k`` Jacobi iterations from the indicator of the target (only
value-0 states are fixed; value-1 states are not, their bounded value can be smaller); the returned
policy is the greedy choice of the last iteration, i.e. the optimal first decision with ``k`` steps to go.
A sweep that changes no value (to the last bit) is a fixed point of the sweeps, so the iteration stops
there: the remaining ones would repeat it exactly. With ``certify="below"`` (or ``"lower"``) it also stops
once no value changes by more than :data:`BELOW_CHANGE` times the precision in a sweep (relative: times the
largest value): the iterates rise monotonically to the ``k``-step values, so these are sound lower bounds
of them (``error_bound`` ``inf`` unless all ``k`` iterations ran).

Both the precomputation and the sweeps are vectorised numpy/scipy; on models from
:data:`bmdp_mc.solvers._kernels.THRESHOLD` transitions, compiled numba kernels are used instead when numba
is installed (same results, several times faster).
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..imdp import IMDP, SUM_TOLERANCE
from ..ragged import ranges
from . import _certify, _kernels
from ._bellman import Bellman
from ._graph import Graph
from .problem import Nature, Problem, Solution

__all__ = ["DEFAULT_PRECISION", "CERTIFY", "reachability", "next_step"]


#: Default precision of unbounded values: relative, as Storm's and PRISM's default.
DEFAULT_PRECISION = 1e-6
#: Brackets narrower than this many times their upper end count as met (floating-point rounding: about 9 ulp).
ROUNDING = 2e-15
#: ``certify="below"`` stops when no value changes by more than this times the precision in one sweep
#: (relative precision: times the largest value; not each value's own: iterated from below, values such as
#: 1e-13 on slowly mixing chains, or 1e-150, keep rising by large relative steps for tens of thousands of
#: sweeps, while the largest values have long settled).
BELOW_CHANGE = 1e-4
#: ``certify="both"`` first iterates from below alone and tries certificates of the upper end
#: (:mod:`bmdp_mc.solvers._certify`) after this many sweeps in all, again after the next number, and once
#: more when the lower vector has settled (slowly mixing chains); interval iteration only when they fail.
#: (The greedy pair of the warehouse abstractions' products is optimal after some 300 to 500 sweeps.)
OPTIMISTIC_SWEEPS = (256, 1024)
#: ... and only for precisions from this one: a finer candidate's raise is at the level of floating-point
#: rounding, where a floating-point fixed point of the lower iteration passes ``T(U) <= U`` (up to rounding)
#: whatever its distance to the value (rounding errors add up along slowly mixing paths).
OPTIMISTIC_MIN_PRECISION = 1e-12
#: The greedy pair's certificate (one sparse LU factorisation) only after this many sweeps from below: it
#: is for slowly mixing chains, while on quickly mixing ones interval iteration is cheap, and there (random
#: graphs: expanders) the factorisation fills in without bound (10^4-state random IMDPs' products: > 400 s).
PAIR_MIN_SWEEPS = 200
#: ... or on at most this many free states, where any factorisation is cheap (a tiny value can rise slowly
#: while the change threshold, relative to the largest value, is met after a few sweeps).
PAIR_ANY_SIZE = 4000
#: What ``certify`` accepts: both ends of the bracket certified, or only the lower end (see the module docstring).
CERTIFY = ("both", "below", "lower")


def reachability(problem: Problem, *, precision: float, relative: bool, complement: bool, certify: str,
                 max_iterations: int, kernels: str) -> Solution:
    """Optimal probability of ``constraint U target`` (``F target`` without constraint, ``U<=steps`` when
    step-bounded) of a :attr:`~bmdp_mc.solvers.problem.Kind.REACH` problem.

    Parameters
    ----------
    precision : certified error of every unbounded value: ``|values - exact| <= precision * exact`` when
        ``relative``, else ``<= precision``.
    complement : the precision applies to ``1 - value`` (for ``G``, ``W``, ``R`` by duality).
    certify : ``"both"``: interval iteration, both ends of the bracket certified to the precision;
        ``"below"``: value iteration from below only, ``values`` a sound lower bound whose distance to the
        value is certified only when a cheap upper candidate passes (see the module docstring);
        ``"lower"``: the same without trying any candidate (``error_bound`` ``inf``).
    max_iterations : give up (``converged=False``, the bracket still certified) after this many iterations.
    kernels : ``"auto"``, ``"numba"`` or ``"numpy"`` (see :func:`bmdp_mc.solvers._kernels.select`).
    """
    started = time.perf_counter()
    model, target, steps, maximize = problem.model, problem.target, problem.steps, problem.maximize
    n = model.num_states
    constraint = np.ones(n, dtype=bool) if problem.constraint is None else problem.constraint
    nature_max = problem.nature is Nature.OPTIMISTIC
    kernels = _kernels.select(kernels, model.num_transitions)
    graph = Graph(model, kernels)
    candidates = constraint & ~target

    positive = graph.positive(target, candidates, maximize=maximize, nature_max=nature_max)
    if steps is None:
        one, one_witness = graph.almost_sure(target, candidates, positive, maximize=maximize, nature_max=nature_max)
        free = positive & ~one
        v = one.astype(np.float64)
    else:
        one, one_witness = target, np.full(n, -1, dtype=np.int64)
        free = positive & ~target
        v = target.astype(np.float64)

    F = np.flatnonzero(free)
    bell = _restrict(model, graph, F, nature_max=nature_max, maximize=maximize, kernels=kernels)
    iterations, converged = 0, True
    q = np.zeros(0)
    below, above, certified, optimistic, centred = v, v, True, False, False
    if len(F):
        if steps is not None:
            early = certify in ("below", "lower")  # stop once settled: lower bounds of the bounded values
            iterations, converged, q = bell.run(v, F, limit=steps, tolerance=BELOW_CHANGE * precision if early else 0.0,
                                                bounded=True, relative=relative)
            below = above = v
            if early and iterations < steps:
                certified, above = False, v.copy()
                above[F] = 1.0
        elif certify in ("below", "lower"):
            iterations, converged, above, _ = _iterate_below(bell, v, F, precision=precision, relative=relative,
                                                             complement=complement, maximize=maximize,
                                                             limit=max_iterations, within=False,
                                                             candidates=certify == "below")
            certified = above is not None
            if not certified:
                above = v.copy()
                above[F] = 1.0  # no certificate: only the trivial upper bound
            below = v
            v = below.copy()
        else:
            below, found, centred, start = v, None, False, v.copy()
            tries = OPTIMISTIC_SWEEPS + (max_iterations,) if not complement and precision >= OPTIMISTIC_MIN_PRECISION else ()
            for total in tries:  # the optimistic try first
                more, met, found, centred = _iterate_below(
                    bell, v, F, precision=precision, relative=relative, complement=False, maximize=maximize,
                    limit=max(0, min(total, max_iterations) - iterations), within=True,
                    unique=lambda: _no_end_component(model, graph, F), before=iterations)
                iterations += more
                if found is not None or met or iterations >= max_iterations:
                    break  # certified, or a settled lower vector: more sweeps would not change the candidates
            optimistic = found is not None
            if optimistic:
                above, converged = found, True
            else:
                # interval iteration from the start: its extrapolating candidates read the lower vector's
                # first increments (started from the try's vector, the slow-mixing regress case stalls)
                v[:] = start
                upper = _restrict(model, graph, F, nature_max=nature_max, maximize=maximize, kernels=kernels)
                above = v.copy()
                above[F] = 1.0  # T(1) <= 1: a sound start from above
                more, converged = _interval_iteration(
                    model, graph, bell, upper, below, above, F, precision=precision, relative=relative,
                    complement=complement, max_iterations=max_iterations - iterations, nature_max=nature_max)
                iterations += more
            np.minimum(below, above, out=below)  # rounding can cross them at a state decided to the last bit
            # certified by interval iteration or the pair: the midpoint; else the lower end (what value iteration
            # from below gives; also after the optimistic try's raised lower vector: its upper end)
            middle = converged and (centred or not optimistic)
            v = below + 0.5 * (above - below) if middle else below.copy()
        if steps is None:
            # the policy from the lower end, which rose to the value from below (as plain value iteration's)
            q = bell.evaluate(below)

    # near-optimal choices are first taken within 100 times the lower end's change threshold of the best
    # (relative; widened only where no attractor choice is found, see _attaining)
    policy = _policy(model, graph, bell, F, q, below, target, candidates, positive, one, one_witness,
                     maximize=maximize, nature_max=nature_max, tolerance=BELOW_CHANGE * precision,
                     bounded=steps is not None)
    np.clip(v, 0.0, 1.0, out=v)  # lower bounds summing to 1 + rounding could push a value past 1
    if not len(F) or (steps is not None and certified):
        bound = 0.0
    elif certify in ("below", "lower") or (optimistic and not centred):
        bound = float(np.max(above[F] - below[F])) if certified else math.inf
    else:
        bound = 0.5 * float(np.max(above[F] - below[F]))
    return Solution(
        values=v, policy=policy, iterations=iterations, converged=converged, seconds=time.perf_counter() - started,
        error_bound=bound, below=np.clip(below, 0.0, 1.0), above=np.clip(above, 0.0, 1.0),
        precision=precision, relative=relative,
    )


def next_step(problem: Problem, *, kernels: str) -> Solution:
    """Optimal probability of ``X target`` of a :attr:`~bmdp_mc.solvers.problem.Kind.NEXT` problem: one exact
    Bellman step from the indicator of the target at every state (``error_bound`` 0)."""
    started = time.perf_counter()
    model, target, maximize = problem.model, problem.target, problem.maximize
    kernels = _kernels.select(kernels, model.num_transitions)
    graph = Graph(model, kernels)
    everything = np.arange(model.num_states)
    bell = _restrict(model, graph, everything, nature_max=problem.nature is Nature.OPTIMISTIC, maximize=maximize,
                     kernels=kernels)
    indicator = target.astype(np.float64)
    q = bell.evaluate(indicator)  # sorts the orders for the indicator (both paths)
    best = bell.state_values(q)
    rep = np.repeat(np.arange(model.num_states), np.diff(bell.co))
    sign = 1.0 if maximize else -1.0
    policy = _argext(sign * q, bell.co, sign * best, rep)
    values = np.clip(best, 0.0, 1.0)
    return Solution(values=values, policy=policy, iterations=1, converged=True,
                    seconds=time.perf_counter() - started, error_bound=0.0, below=values, above=values)


# ---------------------------------------------------------------------- internals
def _restrict(model: IMDP, graph: Graph, F: np.ndarray, *, nature_max: bool, maximize: bool, kernels=None) -> Bellman:
    """The Bellman operator on the choices of the states ``F``."""
    k = graph.k[F]
    choices = ranges(model.choice_offsets[F], k)
    blen = graph.blen[choices]
    branches = ranges(model.branch_offsets[choices], blen)
    co = np.zeros(len(F) + 1, dtype=np.int64)
    np.cumsum(k, out=co[1:])
    bo = np.zeros(len(choices) + 1, dtype=np.int64)
    np.cumsum(blen, out=bo[1:])
    free = np.zeros(model.num_states, dtype=bool)
    free[F] = True
    succ, lo, hi = model.successors[branches], model.lower[branches], model.upper[branches]
    del branches  # the largest temporary: gone before the operator's own arrays are made
    bell = Bellman(model.num_states, co, bo, succ, lo, hi, nature_max=nature_max, maximize=maximize,
                   kernels=kernels, free=free, owned=True)
    bell.choices = choices  # global index of each local choice
    return bell


def _iterate_below(bell: Bellman, v: np.ndarray, F: np.ndarray, *, precision: float, relative: bool,
                   complement: bool, maximize: bool, limit: int, within: bool,
                   unique: Callable[[], bool] | None = None,
                   candidates: bool = True, before: int = 0) -> tuple[int, bool, np.ndarray | None, bool]:
    """Value iteration from below on ``F`` (``v`` in place, at most ``limit`` sweeps) until no value changes
    by more than :data:`BELOW_CHANGE` times the precision in a sweep (times the largest value when
    ``relative``; absolute for a ``complement`` precision, whose reference ``1 - value`` the lower vector
    does not bound from the safe side), then the cheap certificates of an upper end
    (:mod:`bmdp_mc.solvers._certify`): the raised lower vector (if the threshold was met), then the greedy
    pair's exact value (not for a ``complement`` precision), with ``within``: only one within the
    precision of the lower end. ``unique``: tells whether the fixed point is unique, so that the pair may
    raise ``v`` too (in place). Without ``candidates``, none is tried. The pair only once ``before``
    (sweeps done already) and this call's sweeps reach :data:`PAIR_MIN_SWEEPS`, or on at most
    :data:`PAIR_ANY_SIZE` states. Returns (iterations, threshold met,
    certified upper vector or None, whether the pair raised ``v``: then both ends lie about equally far
    from its exact value)."""
    rel = relative and not complement
    iterations, met, _ = bell.run(v, F, limit=limit, tolerance=BELOW_CHANGE * precision, bounded=False,
                                  relative=rel)
    found, centred = None, False
    if not candidates:
        return iterations, met, found, centred
    if met:
        found = _certify.raised(bell, v, F, precision=precision, relative=relative, complement=complement)
    slow = before + iterations >= PAIR_MIN_SWEEPS or len(F) <= PAIR_ANY_SIZE
    if found is None and not complement and slow:  # the pair needs the greedy choices right, not a settled vector
        def acceptable(low: np.ndarray, high: np.ndarray) -> bool:
            return not within or bool(np.all(high - low <= precision * (low if relative else 1.0)))

        got = _certify.pair(bell, v, F, maximize=maximize, acceptable=acceptable, unique=unique)
        if got is not None:
            centred = bool(np.any(got[0][F] > v[F]))
            v[F], found = got[0][F], got[1]
    return iterations, met, found, centred


def _interval_iteration(model: IMDP, graph: Graph, bell: Bellman, upper: Bellman, below: np.ndarray,
                        above: np.ndarray, F: np.ndarray, *, precision: float, relative: bool, complement: bool,
                        max_iterations: int, nature_max: bool) -> tuple[int, bool]:
    """Narrow the bracket ``below <= value <= above`` on ``F`` in place until it meets the precision.

    ``below`` rises by value iteration from below, ``above`` falls by value iteration from a vector with
    ``T(above) <= above`` (every iterate keeps that property, so it stays above the least fixed point, the
    value). Where end components let ``above`` stall at a larger fixed point, or it falls slowly, a
    candidate is tried after each round on the stalled states: the limit of ``below`` extrapolated from its
    last two increments (a geometric tail), raised by a small fraction of the precision, made constant
    (its maximum) on every strongly connected set of stalled states, and capped by ``above``; it replaces
    ``above`` only if ``T(candidate) <= candidate`` (Knaster-Tarski: then it is above the least fixed point
    too). If that fails, the end components of the stalled states are deflated (Haddad and Monmege;
    Baier et al.'s interval iteration): on each maximal set in which the controller has choices at which
    nature can (nature maximising) or must (minimising) keep the mass inside, ``above`` is lowered to the
    best value of a choice that leaves it, the candidate again accepted only if ``T(candidate) <=
    candidate``. Where no end component exists among the states ``F`` (the fixed point is then unique),
    ``below`` may likewise be raised to the extrapolated limit lowered by a fraction of the precision,
    accepted only if ``T(candidate) >= candidate`` (then it is below the unique fixed point). Returns
    (iterations, converged).
    """
    iterations, chunk, unique = 0, 64, None
    args = dict(precision=precision, relative=relative, complement=complement, floor=ROUNDING)
    while True:
        before, low_before = above[F].copy(), below[F].copy()
        it, converged = bell.run_interval(upper, below, above, F, limit=min(chunk, max_iterations - iterations), **args)
        iterations += it
        if converged or iterations >= max_iterations:
            return iterations, converged
        # two more sweeps: the last two increments of ``below`` extrapolate its geometric tail
        steps = [below[F].copy()]
        for _ in range(2):
            it, converged = bell.run_interval(upper, below, above, F, limit=1, **args)
            iterations += it
            if converged:
                return iterations, converged
            steps.append(below[F].copy())
        d1, d2 = steps[1] - steps[0], steps[2] - steps[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.clip(np.where(d1 > 0, d2 / d1, 0.0), 0.0, 1.0 - 1e-12)
        guess = steps[2] + d2 * r / (1.0 - r)
        if unique is None:
            unique = _no_end_component(model, graph, F)
        raised_low = unique and _raise_below(bell, below, above, F, guess, precision=precision, relative=relative,
                                             complement=complement)
        improved = _try_candidate(model, upper, below, above, F, before, guess, precision=precision,
                                  relative=relative, complement=complement) or raised_low
        deflated = False
        if not improved:
            improved = deflated = _deflate(model, graph, upper, below, above, F, before, nature_max=nature_max)
        if not improved and np.array_equal(before, above[F]) and np.array_equal(low_before, below[F]):
            return iterations, False  # both ends at fixed points to the last bit: iterating cannot help
        chunk = 16 if deflated else min(2 * chunk, 4096)  # deflation works best repeated often


def _try_candidate(model: IMDP, upper: Bellman, below: np.ndarray, above: np.ndarray, F: np.ndarray,
                   before: np.ndarray, guess: np.ndarray, *, precision: float, relative: bool,
                   complement: bool) -> bool:
    """Replace ``above`` by a smaller certified upper vector where it stalls (see :func:`_interval_iteration`)."""
    lo, hi = below[F], above[F]
    gap = hi - lo
    stalled = (before - hi) <= 0.01 * gap
    stalled &= gap > 0
    if not stalled.any():
        return False
    scale = precision * (((1.0 - lo) if complement else lo) if relative else np.ones(len(lo)))
    local = np.full(model.num_states, -1, dtype=np.int64)
    S = F[stalled]
    local[S] = np.arange(len(S))
    # edges between stalled states along any branch that can carry mass
    co, bo = model.choice_offsets, model.branch_offsets
    choices = ranges(co[S], co[S + 1] - co[S])
    lens = bo[choices + 1] - bo[choices]
    branches = ranges(bo[choices], lens)
    src = np.repeat(np.repeat(np.arange(len(S)), co[S + 1] - co[S]), lens)
    dst = local[model.successors[branches]]
    keep = (dst >= 0) & (model.upper[branches] > 0)
    graph = sp.csr_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(len(S), len(S)))
    _, comp = connected_components(graph, directed=True, connection="strong")
    for fraction in (0.0, 1e-6, 1e-3, 0.1):  # the smallest raise that verifies: well inside the precision
        raised = np.maximum(guess[stalled], lo[stalled]) + fraction * scale[stalled]
        top = np.full(comp.max() + 1, -np.inf)
        np.maximum.at(top, comp, raised)
        cand = hi.copy()
        cand[stalled] = np.minimum(hi[stalled], top[comp])
        w = above.copy()
        w[F] = cand
        image = upper.image(w, F)
        if np.all(image <= cand * (1.0 + 4 * np.finfo(float).eps)):
            above[F] = cand
            return True
    return False


def _no_end_component(model: IMDP, graph: Graph, F: np.ndarray, rounds: int = 64) -> bool:
    """True when no set of states of ``F`` can be kept forever by some choice and some distribution of nature
    (peeling states without such a choice, at most ``rounds`` times; False when undecided)."""
    inside = np.zeros(model.num_states, dtype=bool)
    inside[F] = True
    for _ in range(rounds):
        can = graph.stays(inside, True) & inside[graph.cs]
        keep = np.zeros(model.num_states, dtype=bool)
        keep[graph.cs[can]] = True
        keep &= inside
        if not keep.any():
            return True
        if np.array_equal(keep, inside):
            return False
        inside = keep
    return False


def _raise_below(bell: Bellman, below: np.ndarray, above: np.ndarray, F: np.ndarray, guess: np.ndarray, *,
                 precision: float, relative: bool, complement: bool) -> bool:
    """Raise ``below`` toward the extrapolated limit ``guess`` where ``T(candidate) >= candidate`` (sound only
    with a unique fixed point, see :func:`_interval_iteration`)."""
    lo, hi = below[F], above[F]
    scale = precision * (((1.0 - lo) if complement else lo) if relative else np.ones(len(lo)))
    for fraction in (1e-6, 1e-3, 0.1):
        cand = np.maximum(lo, np.minimum(guess - fraction * scale, hi))
        if np.array_equal(cand, lo):
            return False
        w = below.copy()
        w[F] = cand
        if np.all(bell.image(w, F) >= cand * (1.0 - 4 * np.finfo(float).eps)):
            below[F] = cand
            return True
    return False


def _stalled(below: np.ndarray, above: np.ndarray, F: np.ndarray, before: np.ndarray) -> np.ndarray:
    """Local mask of the states of ``F`` whose upper end fell by less than 1 % of their bracket in a round."""
    gap = above[F] - below[F]
    return ((before - above[F]) <= 0.01 * gap) & (gap > 0)


def _deflate(model: IMDP, graph: Graph, upper: Bellman, below: np.ndarray, above: np.ndarray, F: np.ndarray,
             before: np.ndarray, *, nature_max: bool) -> bool:
    """Lower ``above`` on the end components of the stalled states to their best exit (see
    :func:`_interval_iteration`); keep it only if ``T(candidate) <= candidate``."""
    n = model.num_states
    inside = np.zeros(n, dtype=bool)
    inside[F[_stalled(below, above, F, before)]] = True
    if not inside.any():
        return False
    bo, succ = model.branch_offsets, model.successors
    comp = np.full(n, -1, dtype=np.int64)
    while True:
        states = np.flatnonzero(inside)
        local = np.full(n, -1, dtype=np.int64)
        local[states] = np.arange(len(states))
        ch = ranges(model.choice_offsets[states], graph.k[states])
        if not comp[states].min() >= 0:  # first round: one component, the whole set
            comp[states] = 0
        # choices whose mass nature can (max) or must (min) keep inside their state's component
        lens = graph.blen[ch]
        br = ranges(bo[ch], lens)
        starts = np.zeros(len(ch), dtype=np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        own = np.repeat(comp[graph.cs[ch]], lens)
        inn = (comp[succ[br]] == own) & inside[succ[br]]
        lo_in = np.add.reduceat(np.where(inn, model.lower[br], 0.0), starts)
        hi_in = np.add.reduceat(np.where(inn, model.upper[br], 0.0), starts)
        lo_out = np.add.reduceat(np.where(inn, 0.0, model.lower[br]), starts)
        hi_out = np.add.reduceat(np.where(inn, 0.0, model.upper[br]), starts)
        if nature_max:
            stay = (lo_out == 0) & ((hi_out == 0) | (hi_in >= 1.0 - SUM_TOLERANCE))
        else:
            stay = (hi_out == 0) | ((lo_out == 0) & (lo_in >= 1.0 - SUM_TOLERANCE))
        keep_br = np.repeat(stay, lens) & inn & (model.upper[br] > 0)
        src = local[np.repeat(graph.cs[ch], lens)[keep_br]]
        dst = local[succ[br][keep_br]]
        g = sp.csr_matrix((np.ones(len(src)), (src, dst)), shape=(len(states), len(states)))
        _, label = connected_components(g, directed=True, connection="strong")
        has_stay = np.zeros(len(states), dtype=bool)
        has_stay[local[graph.cs[ch[stay]]]] = True
        new_comp = np.where(has_stay, label, -1)
        # a state stays only if some staying choice keeps it in its new component: iterate until stable
        if np.array_equal(new_comp, comp[states]):
            break
        comp[:] = -1
        comp[states] = new_comp
        inside[states[new_comp < 0]] = False
        if not inside.any():
            return False
    states = np.flatnonzero(inside)
    # best exit per component: the largest value at ``above`` of a choice that does not stay
    q = upper.evaluate(above)
    value = np.full(model.num_choices, -np.inf)
    value[upper.choices] = q
    exits = ch[~stay]
    best = np.full(int(comp.max()) + 1, 0.0)
    np.maximum.at(best, comp[graph.cs[exits]], value[exits])
    w = above.copy()
    w[states] = np.minimum(above[states], best[comp[states]])
    if np.array_equal(w, above):
        return False
    image = upper.image(w, F)
    if np.all(image <= w[F] * (1.0 + 4 * np.finfo(float).eps)):
        above[F] = w[F]
        return True
    return False


def _first_per_state(states: np.ndarray, choices: np.ndarray, out: np.ndarray) -> None:
    """``out[state] = choice`` keeping, per state, the first pair in the given order."""
    out[states[::-1]] = choices[::-1]


def _policy(model, graph, bell, F, q, v, target, candidates, positive, one, one_witness, *,
            maximize, nature_max, tolerance, bounded) -> np.ndarray:
    co = model.choice_offsets
    pol = co[:-1].copy()  # global choice index per state; default: the first choice
    if len(F):
        lco = bell.co
        best = bell.state_values(q)
        rep = np.repeat(np.arange(len(F)), np.diff(lco))
        if maximize:
            arg = lco[:-1] + _argext(q, lco, best, rep)
        else:
            arg = lco[:-1] + _argext(-q, lco, -best, rep)
        pol[F] = bell.choices[arg]
        if maximize and not bounded:
            _attaining(model, graph, bell, F, q, v, best, rep, one, pol, nature_max=nature_max, tolerance=tolerance)
    if maximize and not bounded:
        has = one_witness >= 0
        pol[has] = one_witness[has]
    if not maximize:
        # value-0 states: a choice at which nature cannot make progress toward the target
        zero = np.flatnonzero(candidates & ~positive)
        if len(zero):
            ch = ranges(co[zero], graph.k[zero])
            fails = ~graph.progress(ch, positive, nature_max)
            _first_per_state(graph.cs[ch[fails]], ch[fails], pol)
    return pol - co[:-1]


def _argext(q, lco, best, rep):
    """Local index of the first choice of each state attaining ``best`` (max)."""
    hit = np.flatnonzero(q >= best[rep])
    out = np.zeros(len(best), dtype=np.int64)
    _first_per_state(rep[hit], hit - lco[:-1][rep[hit]], out)
    return out


def _attaining(model, graph, bell, F, q, v, best, rep, one, pol, *, nature_max, tolerance):
    """Maximising controller on the states ``F`` of value in (0, 1): among near-optimal choices, an attractor
    strategy toward the value-1 states, so the policy cannot loop forever among equal values."""
    candidates = np.zeros(model.num_states, dtype=bool)
    candidates[F] = True
    flags = None
    if nature_max:
        support = bell.optimal_support(v, tie=max(1e-12, 10 * tolerance))
        # the operator's branches are those of its choices, in increasing order: a mask, not an index (8 bytes
        # per transition at the plan's peak of memory)
        chosen = np.zeros(model.num_choices, dtype=bool)
        chosen[bell.choices] = True
        flags = np.zeros(model.num_transitions, dtype=bool)
        flags[np.repeat(chosen, graph.blen)] = support
        del support, chosen
    eps = max(1e-9, 100 * tolerance)
    done = np.zeros(len(F), dtype=bool)
    while True:
        allowed = np.zeros(model.num_choices, dtype=bool)
        allowed[bell.choices[q >= best[rep] * (1.0 - eps)]] = True  # relative: values may be tiny
        _, witness = graph.attractor(one, candidates, controller_exists=True, nature_max=nature_max,
                                     allowed=allowed, flags=flags)
        got = (witness[F] >= 0) & ~done
        pol[F[got]] = witness[F[got]]
        done |= got
        if done.all() or eps >= 1e-4:
            return
        eps *= 10
