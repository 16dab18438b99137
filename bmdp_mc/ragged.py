"""Index arithmetic on ragged (CSR-like) arrays."""

from __future__ import annotations

import numpy as np

__all__ = ["ranges"]


def ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(s, s + l)`` over the pairs, without a Python loop."""
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    ends = np.cumsum(lengths)
    out = np.ones(total, dtype=np.int64)
    nz = lengths > 0
    s, l, e = np.asarray(starts, dtype=np.int64)[nz], lengths[nz], ends[nz]
    out[0] = s[0]
    # at the first position of segment i (i > 0) jump from the last element of segment i-1 to s[i]
    out[(e - l)[1:]] = s[1:] - (s[:-1] + l[:-1] - 1)
    return np.cumsum(out)
