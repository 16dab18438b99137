"""A build gives the same bits whatever the BLAS thread count of the machine (bmdp_mc.numerics)."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from bmdp_mc.abstraction import build
from bmdp_mc.numerics import blas_threads, one_blas_thread


def test_one_blas_thread_sets_and_restores_the_thread_count():
    with threadpool_limits(limits=3, user_api="blas"):
        assert set(blas_threads()) == {3}
        with one_blas_thread():
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {3}


def test_the_build_does_not_depend_on_the_blas_thread_count(small, small_file):
    """OpenBLAS rounds SuperLU's solves with many right-hand sides differently on different thread
    counts; the build runs BLAS on one thread, so three threads give the bits of the default count."""
    with threadpool_limits(limits=3, user_api="blas"):
        built = build(small_file, density=300, jobs=1)
    for name in ("successors", "lower", "upper"):
        assert np.array_equal(getattr(built.imdp, name), getattr(small.imdp, name)), name
    assert np.array_equal(built.policy, small.policy)
