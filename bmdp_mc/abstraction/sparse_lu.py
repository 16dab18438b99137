"""Sparse LU solves with many right-hand sides, as the landing chains need them.

The systems are ``I - P`` with ``P`` the substochastic transition matrix of a chain every node of which
leaves eventually: nonsingular M-matrices, weakly diagonally dominant by rows, for which elimination
with diagonal pivots is stable. SuperLU factorises them with a symmetric minimum-degree ordering and
diagonal pivots (less fill and several times faster than its default partial pivoting); its own solve is slow for a block of right-hand sides (slower than solving the
columns one by one), so the triangular solves over the whole block run as compiled numba loops over
the factors when numba is installed (``BMDP_MC_NO_NUMBA`` unset), else column by column through
SuperLU. Both give the same values up to rounding; a build is bitwise reproducible on one setting.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Callable

import numpy as np
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

__all__ = ["solve_many", "numba_enabled"]

_kernels: tuple[Callable, Callable] | None = None


def numba_enabled() -> bool:
    """numba is installed and not disabled by ``BMDP_MC_NO_NUMBA=1``."""
    if os.environ.get("BMDP_MC_NO_NUMBA", "").lower() in ("1", "true", "yes"):
        return False
    return importlib.util.find_spec("numba") is not None


def _eliminate(indptr, indices, data, b, j):  # pragma: no cover - compiled
    """``b[i] -= F[i, j] b[j]`` for the off-diagonal entries of column ``j`` of the CSC factor ``F``."""
    for p in range(indptr[j], indptr[j + 1]):
        i = indices[p]
        if i != j:
            v = data[p]
            for c in range(b.shape[1]):
                b[i, c] -= v * b[j, c]


def _lower_unit(indptr, indices, data, b):  # pragma: no cover - compiled
    """``b <- L^-1 b`` in place for the unit lower triangular CSC factor ``L``."""
    for j in range(b.shape[0]):
        _eliminate(indptr, indices, data, b, j)


def _upper(indptr, indices, data, b):  # pragma: no cover - compiled
    """``b <- U^-1 b`` in place for the upper triangular CSC factor ``U``."""
    for j in range(b.shape[0] - 1, -1, -1):
        d = 1.0
        for p in range(indptr[j], indptr[j + 1]):
            if indices[p] == j:
                d = data[p]
        for c in range(b.shape[1]):
            b[j, c] /= d
        _eliminate(indptr, indices, data, b, j)


def _compiled() -> tuple[Callable, Callable]:
    global _kernels
    if _kernels is None:
        import numba

        g = globals()
        for name in ("_eliminate", "_lower_unit", "_upper"):  # the callee first: numba resolves it by name
            g[name] = numba.njit(cache=True, nogil=True)(g[name])
        _kernels = (g["_lower_unit"], g["_upper"])
    return _kernels


def solve_many(system: csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """``system^-1 rhs`` for a sparse nonsingular M-matrix ``system`` and a dense (n, k) block ``rhs``."""
    lu = splu(csc_matrix(system), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
              options={"SymmetricMode": True})
    if not numba_enabled():
        return np.column_stack([lu.solve(np.ascontiguousarray(rhs[:, c])) for c in range(rhs.shape[1])]) \
            if rhs.shape[1] else np.zeros(rhs.shape)
    lower, upper = _compiled()
    work = np.empty(rhs.shape)
    work[lu.perm_r] = rhs
    factor_l, factor_u = csc_matrix(lu.L), csc_matrix(lu.U)
    lower(factor_l.indptr, factor_l.indices, factor_l.data, work)
    upper(factor_u.indptr, factor_u.indices, factor_u.data, work)
    return work[lu.perm_c]
