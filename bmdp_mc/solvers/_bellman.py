"""The robust Bellman operator of an interval MDP (O-maximisation), kept incremental across iterations.

Nature's inner problem at a choice with successor values ``v``: give every successor its lower bound,
then hand the remaining mass ``1 - sum(lo)`` to the successors in order of increasing value (nature
minimises) or decreasing value (nature maximises), each up to its gap ``hi - lo``. The resulting
distribution ``p`` depends on ``v`` only through the *order* of the successor values. So the operator
keeps, per choice, a permutation of its branches sorted by value and the distribution it induces,
stored as the data of a sparse (choices x states) matrix ``P``; one application is then ``P @ v``
followed by a per-state max or min over choices. Before each application the stored orders are checked
against the current values in one vectorised pass, and only the choices whose order is violated are
sorted again (after the first few iterations the order of the values rarely changes).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..ragged import ranges
from ._kernels import UNDERFLOW

__all__ = ["Bellman"]


def _segmented_argsort(key: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Permutation sorting ``key`` within consecutive segments of the given lengths (exact, no Python loop
    over segments: segments of equal length are sorted as the rows of one dense matrix; lengths above 16
    are padded to a power of two)."""
    total = len(key)
    out = np.arange(total, dtype=np.int64)
    if total == 0:
        return out
    starts = np.zeros(len(lens), dtype=np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    width = lens.astype(np.int64)
    long = width > 16
    if long.any():
        width[long] = 1 << np.ceil(np.log2(width[long])).astype(np.int64)
    counts = np.bincount(width)
    for w in np.flatnonzero(counts):
        if w < 2:
            continue
        sel = np.flatnonzero(width == w)
        S = starts[sel]
        idx = S[:, None] + np.arange(w)[None, :]
        if w <= 16:  # exact length: full rows
            order = np.argsort(key[idx], axis=1, kind="stable")
            out[idx] = np.take_along_axis(idx, order, axis=1)
            continue
        L = lens[sel]
        valid = np.arange(w)[None, :] < L[:, None]
        mat = np.full((len(sel), w), np.inf)
        mat[valid] = key[idx[valid]]
        order = np.argsort(mat, axis=1, kind="stable")
        out[idx[valid]] = (S[:, None] + order)[valid]
    return out


def _segmented_prefix(values: np.ndarray, lens: np.ndarray) -> np.ndarray:
    """Exclusive prefix sums of ``values`` within consecutive segments of the given lengths, each segment
    summed on its own (segments of equal length as the rows of one dense matrix): a cumulative sum over
    all segments, minus its value at each segment's start, would lose about ``eps`` times the running
    total (1e-13 on models of a thousand choices) to cancellation."""
    out = np.zeros(len(values))
    if len(values) == 0:
        return out
    starts = np.zeros(len(lens), dtype=np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    counts = np.bincount(lens)
    for w in np.flatnonzero(counts):
        if w < 2:
            continue
        idx = starts[lens == w][:, None] + np.arange(w - 1)[None, :]
        out[idx + 1] = np.cumsum(values[idx], axis=1)
    return out


def _gap_met(low, high, precision, relative, complement, floor) -> bool:
    """Vectorised :func:`bmdp_mc.solvers._kernels.gap_met` on the brackets of the given states."""
    if relative:
        allowed = 2.0 * precision * ((1.0 - high) if complement else low)
    else:
        allowed = np.full(len(low), 2.0 * precision)
    return bool(np.all(high - low <= np.maximum(np.maximum(allowed, floor * high), UNDERFLOW)))


class Bellman:
    """The operator restricted to a set of choices (those of the states still to be computed).

    Parameters
    ----------
    n : number of states (length of the value vectors).
    choice_offsets : (nf+1,) local CSR offsets grouping the selected choices by state.
    branch_offsets : (mf+1,) local CSR offsets grouping the selected branches by choice.
    successors, lower, upper : (tf,) per selected branch.
    owned : these three arrays are copies made for the operator, which it may then use as its own (the
        compiled kernels keep them in the stored sorted order, in place, ``upper`` becoming the gaps), instead
        of copying them.
    nature_max : nature maximises (else minimises) the value.
    maximize : the controller maximises (else minimises) over its choices.
    """

    def __init__(self, n, choice_offsets, branch_offsets, successors, lower, upper, *, nature_max, maximize,
                 kernels=None, free=None, owned=False):
        self.n = n
        self.co = np.asarray(choice_offsets, dtype=np.int64)
        self.bo = np.asarray(branch_offsets, dtype=np.int64)
        succ = np.asarray(successors, dtype=np.int64)
        lo = np.asarray(lower, dtype=np.float64)
        self.nature_max = nature_max
        self.maximize = maximize
        self.kernels = kernels  # compiled kernels (:mod:`._kernels`) or None for the numpy path
        self.mf = len(self.bo) - 1
        self.tf = len(succ)
        self.blen = np.diff(self.bo)
        self.rem = 1.0 - np.add.reduceat(lo, self.bo[:-1]) if self.mf else np.zeros(0)
        self.perm = np.arange(self.tf, dtype=np.int64)  # branch of each sorted position
        self._P = None
        if kernels is not None:
            # the compiled kernels keep the branch data in sorted order themselves (no copy in branch order:
            # ``perm`` maps back to it); P is built on demand
            gap = (np.asarray if owned else np.array)(upper, dtype=np.float64)
            np.subtract(gap, lo, out=gap)
            self.succ_perm, self.lo_s, self.gap_s = (succ, lo, gap) if owned else (succ.copy(), lo.copy(), gap)
            self.p_s = np.empty(self.tf)  # nature's distribution in the stored order, kept by the kernels
            kernels.weights(self.bo, self.lo_s, self.gap_s, self.rem, self.p_s)
            self._stale = True
        else:
            self.succ, self.lo = succ, lo
            self.gap = np.asarray(upper, dtype=np.float64) - lo
            self.bc = np.repeat(np.arange(self.mf), self.blen)  # local choice of each branch position
            # positions i such that i + 1 is inside the same choice
            inner = np.ones(max(self.tf - 1, 0), dtype=bool)
            starts = self.bo[1:-1]
            inner[starts[(starts > 0) & (starts < self.tf)] - 1] = False
            self.inner = inner
            self.succ_perm = self.succ.copy()
            self._stale = False
            self._P = self._new_matrix(self.lo.copy(), self.succ)
        self.resorted = 0  # choices sorted again, in total (a diagnostic)
        # lazy order checks (numpy path): a choice's stored order cannot break before the values have drifted
        # by half its slack (smallest gap between neighbours in the order, pairs of fixed states excluded)
        self.free = np.ones(n, dtype=bool) if free is None else np.asarray(free, dtype=bool)
        self._slack = np.zeros(self.mf)  # 0: check at the next refresh
        self._mark = np.zeros(self.mf)  # drift when last checked
        self._drift = 0.0  # total of max |change| over all vectors seen
        self._last = None
        self._full_checks, self._backoff, self._slack_was_full = 0, 0, False
        self._last_in_choice = self.bo[1:] - 1  # positions whose neighbour pair crosses into the next choice
        self._reduce = np.maximum.reduceat if maximize else np.minimum.reduceat

    def _numpy_only(self, name: str) -> None:
        """Refuse ``name`` on a compiled operator: it keeps no branch-order copies, and its stored orders are
        maintained by the kernels (:meth:`run`, :meth:`image`, :meth:`evaluate`)."""
        if self.kernels is not None:
            raise TypeError(f"Bellman.{name} is for the numpy path; a compiled operator is evaluated with "
                            f"run, image or evaluate")

    def _new_matrix(self, data: np.ndarray, successors: np.ndarray) -> sp.csr_matrix:
        P = sp.csr_matrix((data, successors, self.bo), shape=(self.mf, self.n))
        P.has_sorted_indices = True
        return P

    @property
    def P(self) -> sp.csr_matrix:
        """(mf x n) nature's distribution per choice for the stored orders (its data in branch order)."""
        if self._P is None:
            succ = np.empty(self.tf, dtype=np.int64)
            succ[self.perm] = self.succ_perm  # branch order
            self._P = self._new_matrix(np.zeros(self.tf), succ)
        if self._stale:
            self.kernels.distributions(self.perm, self.p_s, self._P.data)
            self._stale = False
        return self._P

    # ------------------------------------------------------------------ order maintenance
    def sort_choices(self, choices: np.ndarray, v: np.ndarray) -> None:
        """Sort the branches of the given local choices by value and recompute their distributions (the
        numpy path: the compiled kernels sort their stored orders themselves)."""
        self._numpy_only("sort_choices")
        if len(choices) == 0:
            return
        lens = self.blen[choices]
        pos = ranges(self.bo[choices], lens)
        b = self.perm[pos]
        key = v[self.succ[b]]
        if self.nature_max:
            key = -key
        b = b[_segmented_argsort(key, lens)]
        self.perm[pos] = b
        self.succ_perm[pos] = self.succ[b]
        gap = self.gap[b]
        before = _segmented_prefix(gap, lens)  # gap mass ahead within the choice
        room = np.repeat(self.rem[choices], lens) - before
        self.P.data[b] = self.lo[b] + np.clip(room, 0.0, gap)
        self.resorted += len(choices)
        self._slack[choices] = 0.0  # a new order: check it afresh

    def sort_all(self, v: np.ndarray) -> None:
        self.sort_choices(np.arange(self.mf), v)

    def run(self, v: np.ndarray, states: np.ndarray, *, limit: int, tolerance: float, bounded: bool,
            relative: bool = False):
        """Iterate ``v[states] = opt_c O-opt_c(v)`` in place: exactly ``limit`` times when ``bounded`` (Jacobi;
        fewer when an iteration changes no value, as every further one would repeat it, or, with a
        ``tolerance`` above 0, none by more than it, as below), else until no
        value changes by more than ``tolerance`` (when ``relative``: times the largest value of ``states``;
        changes below :data:`~bmdp_mc.solvers._kernels.UNDERFLOW` count as none) or ``limit``
        iterations (Gauss-Seidel in the compiled kernels, Jacobi in the numpy path).

        Returns (iterations, converged, q) with ``q`` the choice values of the last iteration."""
        if self.kernels is not None:
            q = np.zeros(self.mf)
            it, conv = self.kernels.run(states, self.co, self.bo, *self._sorted_arrays(), self.rem, v, q,
                                        self.maximize, self.nature_max, limit, tolerance, bounded, relative)
            self._stale = True
            return int(it), bool(conv), q
        self.sort_all(v)
        it, q, x = 0, np.zeros(self.mf), v[states]
        while it < limit:
            q, new = self.apply(v)
            it += 1
            delta = np.abs(new - x)
            v[states] = new
            x = new
            if bounded:
                if not delta.any():
                    return it, True, q
                if tolerance > 0.0:
                    top = float(np.max(np.abs(new))) if relative else 1.0
                    if float(np.max(delta)) <= tolerance * top:
                        return it, True, q
            elif relative:
                top = float(np.max(np.abs(new))) if len(new) else 0.0
                if (float(np.max(delta)) if len(delta) else 0.0) <= max(tolerance * top, UNDERFLOW):
                    return it, True, q
            elif (float(np.max(delta)) if len(delta) else 0.0) <= tolerance:
                return it, True, q
        return it, bounded, q

    def run_interval(self, upper: "Bellman", low: np.ndarray, high: np.ndarray, states: np.ndarray, *, limit: int,
                     precision: float, relative: bool, complement: bool, floor: float) -> tuple[int, bool]:
        """Interval iteration: iterate ``low`` (from below, with this operator's stored orders) and ``high``
        (from above, with ``upper``'s: the same operator on other vectors) in place until every state's
        bracket meets the precision (see :func:`bmdp_mc.solvers._kernels.gap_met`) or ``limit`` iterations.

        Gauss-Seidel in the compiled kernels, Jacobi in the numpy path. Returns (iterations, converged)."""
        if self.kernels is not None:
            q = np.zeros(self.mf)
            it, conv = self.kernels.run_interval(
                states, self.co, self.bo, *self._sorted_arrays(), *upper._sorted_arrays(), self.rem, low, high, q,
                self.maximize, self.nature_max, limit, precision, relative, complement, floor)
            self._stale = upper._stale = True
            return int(it), bool(conv)
        it = 0
        self.sort_all(low)
        upper.sort_all(high)
        while not _gap_met(low[states], high[states], precision, relative, complement, floor):
            if it >= limit:
                return it, False
            low[states] = self.apply(low)[1]
            high[states] = upper.apply(high)[1]
            it += 1
        return it, True

    def image(self, u: np.ndarray, states: np.ndarray) -> np.ndarray:
        """``T(u)`` on the local states (one Jacobi application; ``u`` is not changed)."""
        if self.kernels is not None:
            q = np.zeros(self.mf)
            out = np.zeros(len(states))
            self.kernels.sweep(states, self.co, self.bo, *self._sorted_arrays(), self.rem, u, out, q, self.maximize,
                               self.nature_max)
            self._stale = True
            return out
        return self.apply(u)[1]

    def _sorted_arrays(self):
        """(succ, lo, gap, perm, distribution) in the stored sorted order, updated in place by the compiled kernels."""
        return self.succ_perm, self.lo_s, self.gap_s, self.perm, self.p_s

    def evaluate(self, v: np.ndarray) -> np.ndarray:
        """Choice values at ``v`` (nature's optimum per choice) without changing ``v``; orders and ``P`` are
        brought up to date with ``v``."""
        if self.kernels is not None:
            q = np.zeros(self.mf)
            out = np.zeros(len(self.co) - 1)
            states = np.zeros(len(out), dtype=np.int64)  # only for the (discarded) change
            self.kernels.sweep(states, self.co, self.bo, *self._sorted_arrays(), self.rem, v, out, q, self.maximize,
                               self.nature_max)
            self._stale = True
            return q
        return self.apply(v)[0]

    def refresh(self, v: np.ndarray) -> int:
        """Bring the stored orders up to date with ``v``; returns how many choices were sorted again.

        The first call sorts every choice (and computes its distribution). After that only choices whose
        slack is at most twice the drift of the values since their last check are looked at; their order
        is checked, violated ones are sorted again, and their slack is recomputed (the numpy path).
        """
        self._numpy_only("refresh")
        if self._last is None:  # first use: every order and distribution from scratch
            self._last = v.copy()
            self.sort_all(v)
            return self.mf
        if self.tf < 2:
            return 0
        self._drift += float(np.max(np.abs(v - self._last))) * (1 + 1e-12)
        self._last = v.copy()
        need = np.flatnonzero(2 * (self._drift - self._mark) >= self._slack)
        if len(need) == 0:
            return 0
        sign = -1.0 if self.nature_max else 1.0
        if len(need) > self.mf // 4:  # check them all: cheaper than selecting
            w = v[self.succ_perm]
            bad = np.less(sign * w[1:], sign * w[:-1])
            bad &= self.inner
            bad_idx = np.flatnonzero(bad)
            if len(bad_idx) == 0:
                broken = np.zeros(0, dtype=np.int64)
            else:
                c = self.bc[bad_idx]  # non-decreasing
                keep = np.ones(len(c), dtype=bool)
                np.not_equal(c[1:], c[:-1], out=keep[1:])
                broken = c[keep]
                self.sort_choices(broken, v)
            # slack is worth computing only once the orders have settled and it is likely to last
            self._full_checks += 1
            if len(broken) > self.mf // 100 or self._full_checks < self._backoff:
                self._slack[:] = 0.0
                return len(broken)
            if self._slack_was_full:  # the last slack did not even last one refresh: wait longer
                self._backoff = self._full_checks + 2
            if len(broken):
                w = v[self.succ_perm]
            d = np.empty(self.tf)
            np.multiply(sign, w[1:] - w[:-1], out=d[:-1])
            d[self._last_in_choice] = np.inf
            self._slack = np.minimum.reduceat(d, self.bo[:-1])
            self._mark[:] = self._drift
            self._slack_was_full = True
            return len(broken)
        self._slack_was_full = False
        lens = self.blen[need]
        pos = ranges(self.bo[need], lens)
        starts = np.zeros(len(need), dtype=np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        pair = np.zeros(len(pos), dtype=bool)  # pos[i], pos[i + 1] are neighbours inside one choice
        pair[:-1] = self.inner[np.minimum(pos[:-1], self.tf - 2)] & (pos[1:] == pos[:-1] + 1)
        w = v[self.succ_perm[pos]]
        d = np.full(len(w), np.inf)
        d[:-1] = sign * (w[1:] - w[:-1])
        bad = pair & (d < 0)
        resorted = 0
        if bad.any():
            seg = np.repeat(np.arange(len(need)), lens)
            broken = np.zeros(len(need), dtype=bool)
            broken[seg[bad]] = True
            self.sort_choices(need[broken], v)
            resorted = int(broken.sum())
            w = v[self.succ_perm[pos]]
            d[:-1] = sign * (w[1:] - w[:-1])
        fixed = ~self.free[self.succ_perm[pos]]
        d[~pair] = np.inf
        d[:-1][fixed[:-1] & fixed[1:]] = np.inf
        self._slack[need] = np.minimum.reduceat(d, starts)
        self._mark[need] = self._drift
        return resorted

    # ------------------------------------------------------------------ application
    def choice_values(self, v: np.ndarray) -> np.ndarray:
        """(mf,) nature's optimum per choice, for the stored orders (call :meth:`refresh` first)."""
        return self.P @ v

    def state_values(self, q: np.ndarray) -> np.ndarray:
        """(nf,) the controller's optimum over each state's choices."""
        return self._reduce(q, self.co[:-1])

    def apply(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One exact application: refresh the orders, then return (choice values, state values)."""
        self.refresh(v)
        q = self.choice_values(v)
        return q, self.state_values(q)

    # ------------------------------------------------------------------ optimal-face support (for policies)
    def optimal_support(self, v: np.ndarray, tie: float) -> np.ndarray:
        """(tf,) per branch (local order): some distribution optimal for nature at ``v`` (values within
        ``tie`` counted as equal) gives it positive mass. Call :meth:`refresh` with ``v`` first."""
        tf = self.tf
        if tf == 0:
            return np.zeros(0, dtype=bool)
        if self.kernels is not None:
            out = np.zeros(tf, dtype=bool)
            self.kernels.optimal_support(self.bo, *self._sorted_arrays(), v, tie, out)
            return out
        b = self.perm
        w = v[self.succ[b]]
        new_level = np.ones(tf, dtype=bool)
        new_level[1:] = np.abs(w[1:] - w[:-1]) > tie
        new_level[self.bo[:-1]] = True
        starts = np.flatnonzero(new_level)
        level = np.cumsum(new_level) - 1
        p = self.P.data[b]
        lo = self.lo[b]
        mass = np.add.reduceat(p, starts)[level]
        lsum = np.add.reduceat(lo, starts)[level]
        hi = lo + self.gap[b]
        can = (hi > 0) & (mass - (lsum - lo) > 1e-15)
        out = np.zeros(tf, dtype=bool)
        out[b] = can
        return out
