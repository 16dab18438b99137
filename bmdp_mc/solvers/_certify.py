"""Cheap certificates of an upper end for a lower vector from value iteration: upper vectors ``U`` proven
by ``T(U) <= U`` (the optimistic try of :mod:`bmdp_mc.solvers.ivi` and its ``certify="below"``).

The value is the least fixed point of the Bellman operator ``T``, hence below every ``U`` with
``T(U) <= U`` (Knaster-Tarski), end components or not. Two kinds of candidate, both checked that way:

* :func:`raised`: the lower vector raised by a fraction of the precision. It passes where the lower
  vector has settled to a floating-point fixed point and the operator contracts toward the target.
* :func:`pair`: the exact value ``x`` of the greedy pair (the controller's best choice and nature's best
  distribution at the lower vector: a Markov chain), from one sparse LU factorisation, plus ``delta * h``,
  where ``h`` is the pair's expected number of steps in the free states (``h - P h = 1``, the same
  factorisation). Where the pair is optimal, ``T(x) - x`` is rounding only (about 1e-15), and for the
  pair's own choice and distribution ``T(U) - U = (T(x) - x) - delta``, so ``delta`` a few times that
  residual passes. Slowly mixing chains, whose lower vector is still about 1e-9 short when its change
  threshold stops it (the warehouse abstractions' retry loops), are certified this way. Where the pair
  is not optimal yet, the pair at its own value is taken again (policy iteration, a few rounds). Where
  the fixed point is unique (no end components), ``x - delta * h`` with ``T(L) >= L`` is a lower bound
  too, and the bracket is then about ``1e-13`` wide. Where the pair stays in the free states forever (a
  singular system) or is not optimal, the check fails.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._bellman import Bellman
from ._kernels import UNDERFLOW

__all__ = ["raised", "pair", "PAIR_MAX_TRANSITIONS", "PAIR_ROUNDS"]

#: The pair candidate is tried on at most this many transitions of the free states (the LU factorisation's
#: fill-in grows faster than the model; the warehouse product's 1.5 million take about a second).
PAIR_MAX_TRANSITIONS = 20_000_000
#: Slack of the check ``T(U) <= U`` for floating-point rounding (relative to ``U``).
SLACK = 4 * np.finfo(float).eps
#: Policy-iteration rounds of :func:`pair` at most: the greedy pair at the last pair's value, while its
#: residual is more than rounding.
PAIR_ROUNDS = 2
#: A residual ``T(x) - x`` below this times the largest value is rounding (the pair is optimal).
ROUNDING = 1e-13


def _passes(bell: Bellman, w: np.ndarray, F: np.ndarray) -> bool:
    """``T(w) <= w`` on ``F`` up to rounding."""
    return bool(np.all(bell.image(w, F) <= w[F] * (1.0 + SLACK)))


def raised(bell: Bellman, v: np.ndarray, F: np.ndarray, *, precision: float, relative: bool,
           complement: bool) -> np.ndarray | None:
    """``U = min(v + d, 1)`` on ``F`` for the smallest ``d`` among 1e-3, 1e-2, 1e-1 and 1 times the precision
    (times the value, or ``1 - value`` for a ``complement`` precision, when ``relative``; at least
    :data:`~bmdp_mc.solvers._kernels.UNDERFLOW`) that passes, or None. Each such ``U`` is within the
    precision of ``v``. One Bellman application per try."""
    base = v[F]
    if not relative:
        scale = np.ones(len(base))
    else:
        scale = (1.0 - base) if complement else base
    w = v.copy()
    for fraction in (1e-3, 1e-2, 1e-1, 1.0):
        w[F] = np.minimum(base + np.maximum(fraction * precision * scale, UNDERFLOW), 1.0)
        if _passes(bell, w, F):
            return w
    return None


def pair(bell: Bellman, v: np.ndarray, F: np.ndarray, *, maximize: bool,
         acceptable: Callable[[np.ndarray, np.ndarray], bool],
         unique: Callable[[], bool] | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """``(below, above)`` (full vectors) from the greedy pair (see the module docstring), or None.

    The pair is taken at ``v`` and, while its residual ``T(x) - x`` is more than rounding (the pair is not
    optimal yet: ``v`` still far from the value), at its own value ``x`` again, :data:`PAIR_ROUNDS` times
    at most (policy iteration). Then ``above = min(x + delta * h, 1)`` for ``delta`` 4, 40 and 400 times the
    residual (at least a few ulp), the first with ``T(above) <= above``. ``below`` is ``v``, or, where
    ``unique()`` says the fixed point is unique (no end components), ``max(x - delta * h, v)`` if
    ``T(below) >= below`` (then it is below the unique fixed point). Only brackets with
    ``acceptable(below[F], above[F])`` are tried."""
    if len(F) == 0 or bell.tf > PAIR_MAX_TRANSITIONS:
        return None
    at = v
    for _ in range(PAIR_ROUNDS):
        solved = _pair_values(bell, at, F, maximize=maximize)
        if solved is None:
            return None
        x, h = solved
        at = v.copy()
        at[F] = x
        residual = bell.image(at, F) - x
        if np.max(np.abs(residual)) <= ROUNDING * max(float(np.max(x)), UNDERFLOW):
            break
    delta = max(4.0 * float(np.max(np.abs(residual))), SLACK * float(np.max(x)), UNDERFLOW)
    raise_low = unique is not None and unique()
    low, high = v.copy(), v.copy()
    for _ in range(3):
        high[F] = np.minimum(x + delta * h, 1.0)
        low[F] = np.maximum(x - delta * h, v[F]) if raise_low else v[F]
        if not acceptable(low[F], high[F]):
            return None
        if _passes(bell, high, F):
            if raise_low and not np.all(bell.image(low, F) >= low[F] * (1.0 - SLACK)):
                low[F] = v[F]
                if not acceptable(low[F], high[F]):
                    return None
            return low, high
        delta *= 10.0
    return None


def _pair_values(bell: Bellman, v: np.ndarray, F: np.ndarray, *, maximize: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """(x, h) on ``F``: the greedy pair's probability of reaching the decided states' values, clipped to
    ``[v, 1]``, and its expected steps in ``F``; None where the system is singular or the solution not finite."""
    q = bell.evaluate(v)  # also brings nature's stored orders, hence ``P``, up to date with ``v``
    best = bell.state_values(q)
    rep = np.repeat(np.arange(len(F)), np.diff(bell.co))
    sign = 1.0 if maximize else -1.0
    hit = np.flatnonzero(sign * q >= sign * best[rep])
    choice = np.empty(len(F), dtype=np.int64)
    choice[rep[hit][::-1]] = hit[::-1]  # the first attaining choice of each state
    rows = bell.P[choice].tocsc()
    fixed = v.copy()
    fixed[F] = 0.0
    system = (sp.identity(len(F), format="csc") - rows[:, F]).tocsc()
    try:
        lu = spla.splu(system)
    except RuntimeError:  # exactly singular: the pair can stay in F forever
        return None
    x = lu.solve(rows @ fixed)
    h = lu.solve(np.ones(len(F)))
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h)) and np.all(h >= 1.0 - 1e-9)):
        return None
    return np.clip(x, v[F], 1.0), h
