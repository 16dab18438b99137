"""Block solves of the landing chains' M-matrices, compiled and column by column, against scipy's solver."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csc_matrix, identity
from scipy.sparse import random as sparse_random
from scipy.sparse.linalg import spsolve

from bmdp_mc.abstraction.sparse_lu import numba_enabled, solve_many


@pytest.mark.parametrize("compiled", [True, False])
def test_block_solve_matches_scipy(compiled, monkeypatch):
    if compiled and not numba_enabled():
        pytest.skip("numba not installed")
    if not compiled:
        monkeypatch.setenv("BMDP_MC_NO_NUMBA", "1")
    rng = np.random.default_rng(3)
    p = sparse_random(400, 400, density=0.02, random_state=4, format="csr")
    p = csc_matrix(p.multiply(1.0 / (np.asarray(p.sum(axis=1)) + 0.5)))  # substochastic rows
    system = csc_matrix(identity(400) - p)
    rhs = rng.random((400, 9))
    x = solve_many(system, rhs)
    np.testing.assert_allclose(x, spsolve(system, rhs), rtol=1e-12, atol=1e-13)
    assert solve_many(system, rhs[:, :0]).shape == (400, 0)
