"""numba's on-disk cache of the compiled kernels: a second specialisation of the sweep drivers, loaded
from the cache by a later process, runs (numba gives back a cached function without ``parallel`` that
calls one with it wrongly: a segmentation fault)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bmdp_mc.solvers import _kernels

ROOT = Path(__file__).resolve().parents[1]

# a birth-death chain of 30,000 states swept by both drivers; the tolerance's type (int or float) picks
# the specialisation
_SCRIPT = """
import sys
import numpy as np
from bmdp_mc.solvers import _kernels

K = _kernels.compiled()
n = 30_000
succ = np.stack([np.minimum(np.arange(n) + 1, n - 1), np.maximum(np.arange(n) - 1, 0)], 1).ravel()[:-2]
lo, gap = np.tile([0.4, 0.1], n - 1), np.tile([0.5, 0.5], n - 1)
bo, co, states = np.arange(0, 2 * n - 1, 2), np.arange(n), np.arange(n - 1)
rem = 1.0 - lo[0::2] - lo[1::2]
tolerance = 0 if sys.argv[1] == "int" else 0.0
values = []
for driver in ("run", "run_interval"):
    s, l, g, perm, p = succ.copy(), lo.copy(), gap.copy(), np.arange(succ.size), np.empty(succ.size)
    K.weights(bo, l, g, rem, p)
    v, q = np.zeros(n), np.zeros(n - 1)
    v[-1] = 1.0
    if driver == "run":
        K.run(states, co, bo, s, l, g, perm, p, rem, v, q, True, False, 50, tolerance, False, True)
    else:
        high = np.ones(n)
        K.run_interval(states, co, bo, s, l, g, perm, p, s.copy(), l.copy(), g.copy(), perm.copy(), p.copy(),
                       rem, v, high, q, True, False, 50, tolerance, True, False, 1e-15)
    values.append(float(v[n - 2]))
print(values)
"""


@pytest.mark.skipif(not _kernels.enabled(), reason="numba not installed")
def test_a_second_specialisation_loads_from_the_cache(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    outputs = []
    for kind in ("float", "int", "int"):  # compiled and cached, a second one compiled, that one loaded
        done = subprocess.run([sys.executable, "-W", "error::UserWarning", "-c", _SCRIPT, kind], env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0 and done.stderr == "", (kind, done.returncode, done.stderr[-2000:])
        outputs.append(done.stdout)
    assert len(set(outputs)) == 1 and float(outputs[0].strip("[]\n").split(",")[0]) > 0.0
