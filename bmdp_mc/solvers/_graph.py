"""Qualitative (graph) analysis of interval MDPs: who can force, or allow, mass into a set of states.

Nature's qualitative options at a choice depend only on which successors it may give zero or positive
mass, and a ``[0, u]`` interval lets it give zero. For a set ``X`` of states and a choice with bounds
``lo, hi``:

* nature *cannot avoid* ``X`` (every distribution puts mass on ``X``) iff
  ``sum_X lo > 0`` or ``sum_{not X} hi < 1``;
* nature *can reach* ``X`` (some distribution puts mass on ``X``) iff
  ``sum_X hi > 0`` and ``sum_{not X} lo < 1``;
* nature *must stay in* ``Y`` iff ``sum_{not Y} hi == 0`` or ``sum_Y lo >= 1``;
* nature *can stay in* ``Y`` iff ``sum_{not Y} lo == 0`` and ``sum_Y hi >= 1``.

Sums compared with 1 use the model's rounding tolerance :data:`bmdp_mc.imdp.SUM_TOLERANCE` (a sum
within it of 1 counts as 1); sums compared with 0 are exact. The tolerance decides only where the exact
tests cannot: mass that a lower bound forces into a set (``sum_X lo > 0``) always counts, and a set without
upper mass (``sum_X hi == 0``) never does, so a branch of probability 1e-9 or less is not rounded away
(on a point model every test is then exact).

The attractors are computed in vectorised rounds: each round looks only at the choices with a branch
into the states added by the previous round (a reverse CSR index), so its cost is proportional to the
frontier, and the number of rounds is the attractor's depth.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..imdp import IMDP, SUM_TOLERANCE
from ..ragged import ranges

__all__ = ["Graph"]

ONE = 1.0 - SUM_TOLERANCE


def _unique(x: np.ndarray) -> np.ndarray:
    """Sorted distinct values (sort-based: numpy's hash-based ``unique`` is slow on large int arrays)."""
    if len(x) < 2:
        return x
    x = np.sort(x)
    keep = np.empty(len(x), dtype=bool)
    keep[0] = True
    np.not_equal(x[1:], x[:-1], out=keep[1:])
    return x[keep]


def _dedupe(x: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """Distinct values of ``x`` (unordered), in O(len(x)) with a scratch array indexed by value."""
    idx = np.arange(len(x))
    scratch[x] = idx
    return x[scratch[x] == idx]


class Graph:
    """Arrays derived once from an :class:`IMDP` for the qualitative analyses."""

    def __init__(self, model: IMDP, kernels=None):
        self.kernels = kernels  # compiled kernels (:mod:`._kernels`) or None for the numpy path
        self.n, self.m, self.t = model.num_states, model.num_choices, model.num_transitions
        self.co = model.choice_offsets
        self.bo = model.branch_offsets
        self.succ = model.successors
        self.lo = model.lower
        self.hi = model.upper
        self.k = np.diff(self.co)  # choices per state
        self.blen = np.diff(self.bo)  # branches per choice
        self.cs = np.repeat(np.arange(self.n), self.k)  # state of each choice
        # reverse index: branches grouped by successor (a counting sort, through scipy's CSR -> CSC)
        rev = sp.csr_matrix(
            (np.arange(self.t, dtype=np.float64), self.succ, self.bo), shape=(self.m, self.n)
        ).tocsc()
        self.rev_off = rev.indptr.astype(np.int64)
        self.rev = rev.data.astype(np.int64)  # branch ids, grouped by successor
        self.rev_choice = rev.indices.astype(np.int64)  # their choices
        self.sum_lo = np.add.reduceat(self.lo, self.bo[:-1])
        self.sum_hi = np.add.reduceat(self.hi, self.bo[:-1])
        self._scratch_n = np.zeros(self.n, dtype=np.int64)
        self._scratch_m = np.zeros(self.m, dtype=np.int64)

    @cached_property
    def bc(self) -> np.ndarray:
        """(t,) the choice of each branch."""
        return np.repeat(np.arange(self.m), self.blen)

    @cached_property
    def rev_lo(self) -> np.ndarray:
        return self.lo[self.rev]

    @cached_property
    def rev_hi(self) -> np.ndarray:
        return self.hi[self.rev]

    # ------------------------------------------------------------------ per-choice predicates
    def _branches(self, choices: np.ndarray | None):
        """Branch indices of the given choices (all when None) and the start of each choice among them."""
        if choices is None:
            return slice(None), self.bo[:-1]
        lens = self.blen[choices]
        starts = np.zeros(len(choices), dtype=np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        return ranges(self.bo[choices], lens), starts

    def _split(self, choices, inside: np.ndarray, w_in: np.ndarray, w_out: np.ndarray):
        """Per choice: (sum of ``w_in`` over branches into ``inside``, sum of ``w_out`` over branches outside)."""
        br, starts = self._branches(choices)
        inn = inside[self.succ[br]]
        a = np.add.reduceat(np.where(inn, w_in[br], 0.0), starts)
        b = np.add.reduceat(np.where(inn, 0.0, w_out[br]), starts)
        return a, b

    def progress(self, choices, X: np.ndarray, nature_max: bool, flags: np.ndarray | None = None) -> np.ndarray:
        """Per choice: nature can (``nature_max``) or must (otherwise) put positive mass on ``X``.

        With ``flags`` (per branch, bool) the question is instead whether a flagged branch leads into ``X``.
        """
        if choices is not None and len(choices) == 0:
            return np.zeros(0, dtype=bool)
        if flags is not None:
            br, starts = self._branches(choices)
            return np.logical_or.reduceat(X[self.succ[br]] & flags[br], starts)
        h_in, l_out = self._split(choices, X, self.hi, self.lo)
        l_in, h_out = self._split(choices, X, self.lo, self.hi)
        if nature_max:
            return (h_in > 0) & ((l_in > 0) | (l_out < ONE))
        return (l_in > 0) | ((h_in > 0) & (h_out < ONE))

    def stays(self, Y: np.ndarray, nature_max: bool) -> np.ndarray:
        """Per choice: nature can (``nature_max``) or must (otherwise) keep all mass inside ``Y``."""
        h_in, l_out = self._split(None, Y, self.hi, self.lo)
        l_in, h_out = self._split(None, Y, self.lo, self.hi)
        if nature_max:
            return (l_out == 0) & ((h_out == 0) | (h_in >= ONE))
        return (h_out == 0) | ((l_out == 0) & (l_in >= ONE))

    # ------------------------------------------------------------------ attractor
    def attractor(
        self,
        X0: np.ndarray,
        candidates: np.ndarray,
        *,
        controller_exists: bool,
        nature_max: bool,
        allowed: np.ndarray | None = None,
        flags: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Least ``X`` containing ``X0`` closed under adding candidate states whose controller can (``controller_exists``)
        or must pick an allowed choice at which nature can/must put mass on ``X`` (see :meth:`progress`).

        Returns ``X`` and, for ``controller_exists``, a witness choice (global index, -1 where none) per state
        added: the choice that made progress when the state was added, so following witnesses strictly
        decreases the round number (an attractor strategy).
        """
        if self.kernels is not None:
            return self._attractor_compiled(X0, candidates, controller_exists, nature_max, allowed, flags)
        n, m = self.n, self.m
        X = X0.copy()
        witness = np.full(n, -1, dtype=np.int64)
        open_state = candidates & ~X
        cand = open_state[self.cs]
        if allowed is not None:
            cand &= allowed
        if not cand.any():
            return X, witness
        # running sums over the branches into X, per choice: first and second weight of the condition
        if flags is not None:
            w1 = w2 = flags.astype(np.float64)
        elif nature_max:
            w1, w2 = self.hi, self.lo  # h_in > 0 and L - l_in < 1
        else:
            w1, w2 = self.lo, self.hi  # l_in > 0 or H - h_in < 1
        inn = X[self.succ]
        s1 = np.add.reduceat(np.where(inn, w1, 0.0), self.bo[:-1])
        s2 = s1 if flags is not None else np.add.reduceat(np.where(inn, w2, 0.0), self.bo[:-1])
        if flags is not None:
            r1, r2 = flags.astype(np.float64)[self.rev], None
        elif nature_max:
            r1, r2 = self.rev_hi, self.rev_lo
        else:
            r1, r2 = self.rev_lo, self.rev_hi

        def holds(c):
            if flags is not None:
                return s1[c] > 0
            if nature_max:
                return (s1[c] > 0) & ((s2[c] > 0) | (self.sum_lo[c] - s2[c] < ONE))
            return (s1[c] > 0) | ((s2[c] > 0) & (self.sum_hi[c] - s2[c] < ONE))

        ok = np.zeros(m, dtype=bool)
        c0 = np.flatnonzero(cand)
        ok[c0] = holds(c0)
        if controller_exists:
            good = np.flatnonzero(ok)
            witness[self.cs[good]] = good
            state_ok = np.zeros(n, dtype=bool)
            state_ok[self.cs[good]] = True
        else:
            count = np.bincount(self.cs[ok], minlength=n)
            state_ok = count == self.k
        new = np.flatnonzero(open_state & state_ok)
        X[new] = True
        while len(new):
            pos = ranges(self.rev_off[new], self.rev_off[new + 1] - self.rev_off[new])
            c = self.rev_choice[pos]
            if len(c) > m // 8:
                s1 += np.bincount(c, weights=r1[pos], minlength=m)
                if r2 is not None:
                    s2 += np.bincount(c, weights=r2[pos], minlength=m)
            else:
                np.add.at(s1, c, r1[pos])
                if r2 is not None:
                    np.add.at(s2, c, r2[pos])
            c = _dedupe(c, self._scratch_m)
            st = self.cs[c]
            keep = ~ok[c] & cand[c] & ~X[st]
            c, st = c[keep], st[keep]
            hit = holds(c)
            newly, st = c[hit], st[hit]
            if len(newly) == 0:
                break
            ok[newly] = True
            if controller_exists:
                witness[st] = newly
                new = _dedupe(st, self._scratch_n)
            else:
                np.add.at(count, st, 1)
                st = _dedupe(st, self._scratch_n)
                new = st[count[st] == self.k[st]]
            X[new] = True
        if not controller_exists:
            witness[:] = -1
        else:
            witness[~X | X0] = -1
        return X, witness

    def _attractor_compiled(self, X0, candidates, controller_exists, nature_max, allowed, flags):
        X = X0.copy()
        if allowed is None:
            allowed = np.ones(self.m, dtype=bool)
        if flags is not None:
            rf = np.asarray(flags, dtype=bool)[self.rev]  # read only: one array for both weights (True counts 1)
            mode, rw1, rw2, sw2 = 2, rf, rf, np.zeros(self.m)
        elif nature_max:
            mode, rw1, rw2, sw2 = 1, self.rev_hi, self.rev_lo, self.sum_lo
        else:
            mode, rw1, rw2, sw2 = 0, self.rev_lo, self.rev_hi, self.sum_hi
        witness = self.kernels.attractor(X, candidates, allowed, self.co, self.bo, self.cs, self.rev_off,
                                         self.rev_choice, rw1, rw2, sw2, mode, controller_exists, ONE)
        return X, witness

    # ------------------------------------------------------------------ value-0 and value-1 sets
    def positive(self, target: np.ndarray, candidates: np.ndarray, *, maximize: bool, nature_max: bool) -> np.ndarray:
        """States from which the maximiser of the probability can ensure reaching ``target`` with positive probability.

        Its complement is the set of states of value 0.
        """
        X, _ = self.attractor(target, candidates, controller_exists=maximize, nature_max=nature_max)
        return X

    def almost_sure(
        self, target: np.ndarray, candidates: np.ndarray, positive: np.ndarray, *, maximize: bool, nature_max: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """States of value 1 (greatest ``Y`` such that the attractor of ``target`` inside ``Y``, using only choices
        that keep nature inside ``Y``, is ``Y``) and, for a maximising controller, the witness choices of an
        almost-sure strategy there."""
        Y = positive.copy()
        if self.kernels is not None:
            witness = self.kernels.almost_sure(target, candidates, Y, self.co, self.bo, self.succ, self.lo, self.hi,
                                               self.cs, self.rev_off, self.rev_choice, self.rev_lo, self.rev_hi,
                                               self.sum_lo, self.sum_hi, nature_max, maximize, ONE)
            return Y, witness
        while True:
            allowed = self.stays(Y, nature_max)
            X, witness = self.attractor(
                target, candidates & Y, controller_exists=maximize, nature_max=nature_max, allowed=allowed
            )
            if np.array_equal(X, Y):
                return Y, witness
            Y = X
