"""Compiled (numba) kernels of the solver: the fused Bellman sweep and the worklist attractor.

numba is optional and loaded lazily. The solver uses these kernels on models with at least
:data:`THRESHOLD` transitions when numba is installed and ``BMDP_MC_NO_NUMBA`` is not set; otherwise its
pure numpy/scipy code paths, which compute the same quantities in vectorised rounds: on small models they
are as fast as loading the compiled kernels (~0.5 s once per process), on large ones several times
slower.

The functions below are plain Python; :func:`compiled` turns them into numba functions (cached on disk)
on first use.
"""

from __future__ import annotations

import importlib.util
import os
import warnings
from types import SimpleNamespace

import numpy as np

__all__ = ["THRESHOLD", "UNDERFLOW", "LAZY_CHANGE", "LAZY_SWEEPS", "enabled", "compiled", "for_size", "select", "selects_compiled"]

#: Models with at least this many transitions use the compiled kernels (when numba is installed).
THRESHOLD = 100_000
#: Brackets narrower than this count as met whatever the precision: relative precision means nothing near
#: double precision's underflow (1e-308), where values of long products of small probabilities end up.
UNDERFLOW = 1e-250

#: Unbounded iterations where nature maximises keep the stored orders while a sweep changes a value by more
#: than this (see :func:`run`) ...
LAZY_CHANGE = 1e-6
#: ... for at most this many sweeps in a row (then one sweep of the exact operator brings them up to date):
#: fewer exact sweeps on the warehouse products, and none more on random models, whose values would otherwise
#: settle at the stale orders' fixed point first.
LAZY_SWEEPS = 4
#: Choices with more branches than this are sorted again by a Shell sort, shorter ones by an insertion sort.
INSERTION_MAX = 32
#: Iterations over at least this many states sweep them in :data:`BLOCKS` blocks at once (see :func:`run`).
PARALLEL_STATES = 20_000
#: The number of blocks: fixed, so that the values do not depend on the machine's number of cores.
BLOCKS = 2

_compiled: SimpleNamespace | None = None
_ORDER = ("_sort_segment", "weights", "_resorted_value", "sweep", "_blocks", "_sweep_blocks", "run", "gap_met",
          "run_interval", "distributions", "optimal_support", "attractor", "_keeps", "almost_sure")
#: The kernels compiled with ``parallel=True``: the loop over blocks runs in parallel threads, and the drivers
#: that call it are compiled the same way, since numba's cache gives back a function without ``parallel``
#: that calls one with it wrongly from its second specialisation on (a segmentation fault on loading it:
#: numba issues 8578 and 10184).
_PARALLEL = ("_sweep_blocks", "run", "run_interval")
#: What numba says when it compiles those drivers, which have no parallel loop of their own.
_NO_PARALLEL_LOOP = r"\s*The keyword argument 'parallel=True' was specified but no transformation"
prange = range  # numba's prange once compiled


def enabled() -> bool:
    """numba is installed and not disabled by ``BMDP_MC_NO_NUMBA=1``."""
    if os.environ.get("BMDP_MC_NO_NUMBA", "").lower() in ("1", "true", "yes"):
        return False
    return importlib.util.find_spec("numba") is not None


def compiled() -> SimpleNamespace:
    """The compiled kernels (compiling or loading them from numba's cache on the first call)."""
    global _compiled
    if _compiled is None:
        import numba

        g = globals()
        g["prange"] = numba.prange
        warnings.filterwarnings("ignore", message=_NO_PARALLEL_LOOP, category=numba.NumbaPerformanceWarning)
        for name in _ORDER:  # callees first: numba resolves the globals a function calls when compiling it
            g[name] = numba.njit(cache=True, nogil=True, parallel=name in _PARALLEL)(g[name])
        _compiled = SimpleNamespace(**{name: g[name] for name in _ORDER})
    return _compiled


#: What the solvers' ``kernels`` option accepts.
KERNELS = ("auto", "numba", "numpy")


def select(choice: str, transitions: int) -> SimpleNamespace | None:
    """The kernels for ``choice``: ``"auto"`` by model size (:func:`for_size`), ``"numba"`` the compiled
    ones whenever numba is enabled (worth it for repeated solves once they are loaded), ``"numpy"`` none."""
    return compiled() if selects_compiled(choice, transitions) else None


def selects_compiled(choice: str, transitions: int) -> bool:
    """Whether :func:`select` gives the compiled kernels for ``choice`` on a model of ``transitions`` (without
    loading them)."""
    if choice not in KERNELS:
        raise ValueError(f"kernels must be 'auto', 'numba' or 'numpy', got {choice!r}")
    return choice != "numpy" and enabled() and (choice == "numba" or transitions >= THRESHOLD)


def for_size(transitions: int) -> SimpleNamespace | None:
    """The compiled kernels if they are enabled and worth loading for a model of this size, else None.

    The choice depends on the model's size only, never on what the process ran before, so one model gets
    the same numbers in every process (the two paths agree to the stopping tolerance, not to the bit).
    """
    return select("auto", transitions)


def _sort_segment(start, end, succ_s, lo_s, gap_s, perm, v, sign):
    """Sort positions ``start:end`` of the sorted-order arrays by ``sign * v[succ_s]``, moving ``succ_s``,
    ``lo_s``, ``gap_s`` and ``perm`` together: an insertion sort (the stored order of the previous sweep is
    nearly sorted), a Shell sort (gaps 1, 4, 13, 40, ...) for segments longer than :data:`INSERTION_MAX`."""
    length = end - start
    h = 1
    if length > INSERTION_MAX:
        while h < length // 3:
            h = 3 * h + 1
    while h >= 1:
        for i in range(start + h, end):
            key = sign * v[succ_s[i]]
            if not sign * v[succ_s[i - h]] > key:
                continue  # in place already (most positions of a nearly sorted order)
            sj, lj, gj, pj = succ_s[i], lo_s[i], gap_s[i], perm[i]
            j = i
            while j - h >= start and sign * v[succ_s[j - h]] > key:
                succ_s[j], lo_s[j], gap_s[j], perm[j] = succ_s[j - h], lo_s[j - h], gap_s[j - h], perm[j - h]
                j -= h
            succ_s[j], lo_s[j], gap_s[j], perm[j] = sj, lj, gj, pj
        h //= 3


def weights(bo, lo_s, gap_s, rem, p_s, first=0, last=-1):
    """``p_s``: nature's distribution along the stored order of each choice ``first:last`` (all by default):
    every branch its lower bound, and the remaining mass ``rem`` to the branches in order, each up to its gap."""
    if last < 0:
        last = len(bo) - 1
    for c in range(first, last):
        r = rem[c]
        for k in range(bo[c], bo[c + 1]):
            e = min(gap_s[k], max(r, 0.0))
            r -= e
            p_s[k] = lo_s[k] + e


def _resorted_value(c, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, sign):
    """Sort choice ``c``'s branches by value again, recompute its distribution (as :func:`weights`, in the same
    pass as the value: some 5 % of a warehouse product's solve against calling it), and return its value."""
    b0, b1 = bo[c], bo[c + 1]
    _sort_segment(b0, b1, succ_s, lo_s, gap_s, perm, v, sign)
    r = rem[c]
    acc = 0.0
    for k in range(b0, b1):
        e = min(gap_s[k], max(r, 0.0))
        r -= e
        p = lo_s[k] + e
        p_s[k] = p
        acc += p * v[succ_s[k]]
    return acc


def sweep(states, co, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, out, q, maximize, descending, in_place=False,
          lazy=False):
    """One sweep of the robust Bellman operator over the local states ``states`` (global ids).

    ``co``/``bo`` are local CSR offsets (states -> choices -> branches); ``succ_s``, ``lo_s``, ``gap_s`` hold
    each choice's branches in the stored sorted order (``perm`` maps a position to its branch) and ``p_s``
    nature's distribution for that order (:func:`weights`). Each choice is evaluated along its stored order
    while the same pass checks that order; only if the order is violated is the choice sorted again (in
    place), its distribution recomputed, and evaluated once more (``lazy``: not; the value of the stored
    distribution is then at most nature's optimum, which only nature maximising from below may take, see
    :func:`run`). ``q`` receives the value per
    choice and ``out`` the new value per local state. Jacobi (reads ``v`` only) unless ``in_place``
    (Gauss-Seidel: each new value is written to ``v`` at once and used by the states after it). Returns
    the largest absolute change ``max |out - v[states]|``.
    """
    sign = -1.0 if descending else 1.0
    change = 0.0
    for i in range(len(states)):
        best = -np.inf if maximize else np.inf
        for c in range(co[i], co[i + 1]):
            acc = 0.0
            prev = -np.inf
            ordered = True
            for k in range(bo[c], bo[c + 1]):
                w = v[succ_s[k]]
                key = sign * w
                if key < prev:
                    ordered = False
                prev = key
                acc += p_s[k] * w
            if not ordered and not lazy:
                acc = _resorted_value(c, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, sign)
            q[c] = acc
            if maximize:
                best = max(best, acc)
            else:
                best = min(best, acc)
        out[i] = best
        change = max(change, abs(best - v[states[i]]))
        if in_place:
            v[states[i]] = best
    return change


def _blocks(states, co, bo):
    """(B + 1,) boundaries of the blocks of ``states`` (positions): one block below :data:`PARALLEL_STATES`
    states, else :data:`BLOCKS` of about equal numbers of branches."""
    n = len(states)
    count = BLOCKS if n >= PARALLEL_STATES else 1
    bounds = np.zeros(count + 1, dtype=np.int64)
    bounds[count] = n
    total = bo[co[n]] - bo[co[0]]
    i = 0
    for b in range(1, count):
        while i < n and bo[co[i]] - bo[co[0]] < total * b / count:
            i += 1
        bounds[b] = i
    return bounds


def _sweep_blocks(states, bounds, co, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, work, out, q, maximize,
                  descending, in_place, lazy=False):
    """:func:`sweep` over the blocks ``bounds`` of ``states`` in parallel threads: in place (Gauss-Seidel) each
    block on its own copy of ``v`` (``work[b]``), reading the other blocks' values of the previous sweep, and
    ``v`` updated after all blocks; else (Jacobi) every block reading ``v``. The same values whatever the
    number of threads. Returns the largest change."""
    count = len(bounds) - 1
    changes = np.zeros(count)
    for b in prange(count):
        s0 = bounds[b]
        s1 = bounds[b + 1]
        w = v
        if in_place:
            w = work[b]
            w[:] = v
        changes[b] = sweep(states[s0:s1], co[s0:s1 + 1], bo, succ_s, lo_s, gap_s, perm, p_s, rem, w, out[s0:s1],
                           q, maximize, descending, in_place, lazy)
    if in_place:
        for b in range(count):
            for i in range(bounds[b], bounds[b + 1]):
                v[states[i]] = work[b][states[i]]
    return changes.max() if count else 0.0


def run(states, co, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, q, maximize, descending, limit, tolerance, bounded,
        relative=False):
    """Sweeps until no value changes by more than ``tolerance`` in one sweep (when ``relative``: ``tolerance``
    times the largest value of ``states``, and changes below :data:`UNDERFLOW` count as none), or exactly
    ``limit`` sweeps when ``bounded``: fewer when a sweep changes no value to the last bit, since every
    further sweep would then repeat it exactly, or (a ``tolerance`` above 0) when no value changes by more
    than it (the values are then below the ``limit``-step ones: the sweeps raise them monotonically).

    Unbounded: Gauss-Seidel sweeps (new values used at once; still monotone from below, to the same least
    fixed point, in fewer sweeps), in :func:`_blocks` at once (each block Gauss-Seidel, reading the other
    blocks' values of the previous sweep). Where nature maximises, a sweep after one that changed a value by
    more than :data:`LAZY_CHANGE` keeps the stored orders (:func:`sweep` with ``lazy``; at most
    :data:`LAZY_SWEEPS` in a row): any distribution inside the intervals gives at most nature's optimum, so
    the values stay below the least fixed point and still rise; the orders are brought up to date by every
    exact sweep, and only an exact sweep stops the iteration. Bounded: Jacobi sweeps, so that sweep ``k`` is
    exactly the ``k``-step value. Updates ``v`` in place; returns (sweeps done, converged)."""
    out = np.empty(len(states))
    bounds = _blocks(states, co, bo)
    work = np.empty((len(bounds) - 1 if not bounded and len(bounds) > 2 else 0, len(v)))
    it = 0
    lazy = False
    stale = 0  # lazy sweeps in a row
    while it < limit:
        if len(bounds) > 2:
            change = _sweep_blocks(states, bounds, co, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, work, out, q,
                                   maximize, descending, not bounded, lazy)
        else:
            change = sweep(states, co, bo, succ_s, lo_s, gap_s, perm, p_s, rem, v, out, q, maximize, descending,
                           not bounded, lazy)
        it += 1
        if lazy:
            stale += 1
            lazy = change > LAZY_CHANGE and stale < LAZY_SWEEPS
            continue  # not a sweep of the operator itself: it decides nothing
        stale = 0
        lazy = descending and not bounded and change > LAZY_CHANGE
        if bounded:
            same = True
            top = 0.0
            for i in range(len(states)):
                if out[i] != v[states[i]]:
                    same = False
                v[states[i]] = out[i]
                top = max(top, abs(out[i]))
            if same:
                return it, True
            if tolerance > 0.0 and change <= (tolerance * top if relative else tolerance):
                return it, True
        elif relative:
            top = 0.0
            for i in range(len(states)):
                top = max(top, abs(v[states[i]]))
            if change <= max(tolerance * top, UNDERFLOW):
                return it, True
        elif change <= tolerance:
            return it, True
    return it, bounded


def gap_met(states, low, high, precision, relative, complement, floor):
    """Whether every state's bracket ``[low, high]`` has midpoint error ``(high - low) / 2`` within the precision:
    ``precision * ref`` with ``ref`` the bracket's end nearest 0 of the reported quantity (``low`` for the
    probability, ``1 - high`` for its complement), or ``precision`` when not ``relative``; never below ``floor``
    times ``high`` (floating-point rounding) nor below :data:`UNDERFLOW`."""
    for i in range(len(states)):
        s = states[i]
        gap = high[s] - low[s]
        if relative:
            ref = 1.0 - high[s] if complement else low[s]
            allowed = 2.0 * precision * ref
        else:
            allowed = 2.0 * precision
        allowed = max(allowed, floor * high[s], UNDERFLOW)
        if not gap <= allowed:
            return False
    return True


def run_interval(states, co, bo, succ_l, lo_l, gap_l, perm_l, p_l, succ_u, lo_u, gap_u, perm_u, p_u, rem, low, high,
                 q, maximize, descending, limit, precision, relative, complement, floor):
    """Interval iteration: Gauss-Seidel sweeps (in blocks, as in :func:`run`) of ``low`` (from below) and ``high``
    (from above, a vector with ``T(high) <= high``), each with its own stored orders, until :func:`gap_met` or
    ``limit`` sweeps.

    Returns (sweeps done, converged)."""
    out = np.empty(len(states))
    bounds = _blocks(states, co, bo)
    work = np.empty((len(bounds) - 1 if len(bounds) > 2 else 0, len(low)))
    it = 0
    if gap_met(states, low, high, precision, relative, complement, floor):
        return it, True
    while it < limit:
        if len(bounds) > 2:
            _sweep_blocks(states, bounds, co, bo, succ_l, lo_l, gap_l, perm_l, p_l, rem, low, work, out, q, maximize,
                          descending, True)
            _sweep_blocks(states, bounds, co, bo, succ_u, lo_u, gap_u, perm_u, p_u, rem, high, work, out, q, maximize,
                          descending, True)
        else:
            sweep(states, co, bo, succ_l, lo_l, gap_l, perm_l, p_l, rem, low, out, q, maximize, descending, True)
            sweep(states, co, bo, succ_u, lo_u, gap_u, perm_u, p_u, rem, high, out, q, maximize, descending, True)
        it += 1
        if gap_met(states, low, high, precision, relative, complement, floor):
            return it, True
    return it, False


def distributions(perm, p_s, pdata):
    """Nature's distribution per branch (``pdata[branch]``) for the stored orders."""
    for k in range(len(perm)):
        pdata[perm[k]] = p_s[k]


def optimal_support(bo, succ_s, lo_s, gap_s, perm, p_s, v, tie, out):
    """``out[branch]``: some distribution optimal for nature at ``v`` gives the branch positive mass, for the
    stored orders (sorted by ``v``): within a run of successors of equal value (within ``tie``) nature may
    move mass freely, so a branch can get mass if its upper bound is positive and the run's mass exceeds
    what the run's other lower bounds must take."""
    for c in range(len(bo) - 1):
        k = bo[c]
        while k < bo[c + 1]:
            j = k + 1
            while j < bo[c + 1] and abs(v[succ_s[j]] - v[succ_s[j - 1]]) <= tie:
                j += 1
            mass = 0.0
            lsum = 0.0
            for i in range(k, j):
                mass += p_s[i]
                lsum += lo_s[i]
            for i in range(k, j):
                out[perm[i]] = lo_s[i] + gap_s[i] > 0 and mass - (lsum - lo_s[i]) > 1e-15
            k = j


def attractor(X, candidates, allowed, co, bo, cs, rev_off, rev_choice, rw1, rw2, sum_w2, mode, controller_exists, one):
    """Worklist attractor (see :meth:`bmdp_mc.solvers._graph.Graph.attractor`); updates ``X`` in place and
    returns the witness choice per state (-1 where none).

    ``mode`` 0: nature must put mass on X  (s1 > 0 or (s2 > 0 and sum_w2 - s2 < one), with w1 = lo, w2 = hi);
    ``mode`` 1: nature can put mass on X   (s1 > 0 and (s2 > 0 or sum_w2 - s2 < one), with w1 = hi, w2 = lo);
    ``mode`` 2: a flagged branch leads into X (s1 > 0, with w1 = flags).
    ``rw1``/``rw2`` are the weights in reverse-index order (``w[rev]``), read sequentially: the sums over
    the successors in the given ``X`` are scattered from its states (in increasing order of successor, as
    a choice's branches are), then the worklist adds each new state's. Only *live* choices (allowed, of an
    open candidate state, not yet satisfied) are updated.
    """
    n = len(co) - 1
    m = len(bo) - 1
    s1 = np.zeros(m)
    s2 = np.zeros(m)
    live = np.zeros(m, dtype=np.bool_)
    count = np.zeros(n, dtype=np.int64)
    witness = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    head = 0
    tail = 0
    for j in range(n):
        if X[j]:
            for r in range(rev_off[j], rev_off[j + 1]):
                c = rev_choice[r]
                s1[c] += rw1[r]
                s2[c] += rw2[r]
    for s in range(n):
        if X[s] or not candidates[s]:
            continue
        added = False
        for c in range(co[s], co[s + 1]):
            if not allowed[c]:
                continue
            a = s1[c]
            b = s2[c]
            if mode == 0:
                h = a > 0.0 or (b > 0.0 and sum_w2[c] - b < one)
            elif mode == 1:
                h = a > 0.0 and (b > 0.0 or sum_w2[c] - b < one)
            else:
                h = a > 0.0
            if h:
                count[s] += 1
                if controller_exists:
                    witness[s] = c
                    added = True
                    break
            else:
                live[c] = True
        if not controller_exists and count[s] == co[s + 1] - co[s]:
            added = True
        if added:
            queue[tail] = s
            tail += 1
            for c in range(co[s], co[s + 1]):
                live[c] = False
    for i in range(tail):
        X[queue[i]] = True
    while head < tail:
        j = queue[head]
        head += 1
        for r in range(rev_off[j], rev_off[j + 1]):
            c = rev_choice[r]
            if not live[c]:
                continue
            s1[c] += rw1[r]
            s2[c] += rw2[r]
            if mode == 0:
                h = s1[c] > 0.0 or (s2[c] > 0.0 and sum_w2[c] - s2[c] < one)
            elif mode == 1:
                h = s1[c] > 0.0 and (s2[c] > 0.0 or sum_w2[c] - s2[c] < one)
            else:
                h = s1[c] > 0.0
            if h:
                live[c] = False
                s = cs[c]
                count[s] += 1
                if controller_exists or count[s] == co[s + 1] - co[s]:
                    X[s] = True
                    if controller_exists:
                        witness[s] = c
                    queue[tail] = s
                    tail += 1
                    for c2 in range(co[s], co[s + 1]):
                        live[c2] = False
    if not controller_exists:
        witness[:] = -1
    return witness


def _keeps(c, bo, succ, lo, hi, Y, nature_max, one):
    """Whether nature can (``nature_max``) or must keep choice ``c``'s mass inside ``Y``."""
    l_in = 0.0
    h_in = 0.0
    l_out = 0.0
    h_out = 0.0
    for k in range(bo[c], bo[c + 1]):
        if Y[succ[k]]:
            l_in += lo[k]
            h_in += hi[k]
        else:
            l_out += lo[k]
            h_out += hi[k]
    if nature_max:
        return l_out == 0.0 and (h_out == 0.0 or h_in >= one)
    return h_out == 0.0 or (l_out == 0.0 and l_in >= one)


def almost_sure(target, candidates, Y, co, bo, succ, lo, hi, cs, rev_off, rev_choice, rev_lo, rev_hi, sum_lo,
                sum_hi, nature_max, controller_exists, one):
    """Greatest ``Y`` (starting from the given one, updated in place) equal to the attractor of ``target`` inside
    ``Y`` using only choices that keep nature inside ``Y`` (see :meth:`bmdp_mc.solvers._graph.Graph.almost_sure`).
    Returns the witness choices of the last attractor.

    As ``Y`` shrinks, a choice can only stop keeping nature inside it, and only through a successor that
    left it: after the first round, only the allowed choices into the states that left are checked again."""
    m = len(bo) - 1
    n = len(Y)
    allowed = np.empty(m, dtype=np.bool_)
    inside = np.empty(n, dtype=np.bool_)
    left = np.empty(n, dtype=np.int64)  # the states that left Y in the last round
    gone = 0
    if nature_max:
        mode, rw1, rw2, sw2 = 1, rev_hi, rev_lo, sum_lo
    else:
        mode, rw1, rw2, sw2 = 0, rev_lo, rev_hi, sum_hi
    for c in range(m):
        allowed[c] = _keeps(c, bo, succ, lo, hi, Y, nature_max, one)
    while True:
        for i in range(gone):
            j = left[i]
            for r in range(rev_off[j], rev_off[j + 1]):
                c = rev_choice[r]
                if allowed[c]:
                    allowed[c] = _keeps(c, bo, succ, lo, hi, Y, nature_max, one)
        for s in range(n):
            inside[s] = candidates[s] and Y[s]
        X = target.copy()
        witness = attractor(X, inside, allowed, co, bo, cs, rev_off, rev_choice, rw1, rw2, sw2, mode,
                            controller_exists, one)
        gone = 0
        for s in range(n):
            if X[s] != Y[s]:
                left[gone] = s
                gone += 1
            Y[s] = X[s]
        if gone == 0:
            return witness
