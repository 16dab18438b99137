"""The ragged-range helper shared by the product, the solvers and the abstraction's assembly."""

from __future__ import annotations

import numpy as np

from bmdp_mc.ragged import ranges


def test_ranges_is_the_concatenation_of_the_aranges():
    rng = np.random.default_rng(3)
    for _ in range(200):
        k = int(rng.integers(0, 8))
        starts, lengths = rng.integers(0, 50, k), rng.integers(0, 4, k)  # zero lengths included
        expected = np.concatenate([np.arange(s, s + n) for s, n in zip(starts, lengths)] + [np.zeros(0, dtype=np.int64)])
        got = ranges(starts, lengths)
        assert got.dtype == np.int64 and got.tolist() == expected.tolist()
