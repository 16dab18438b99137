"""Ctrl-C during a parallel ``abstract``: SIGINT to the whole process group (as a terminal sends it) at
random moments, in a loop. Every time the command must print one line ``interrupted``, exit 130 within
a few seconds, leave the previous output file intact and no temporary file behind."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import SMALL

ROOT = Path(__file__).resolve().parents[1]
#: Interrupt moments (seconds after the start) are drawn from this range: from the imports to the end of
#: the build (about 2-4 s at this density on two processes), including the save.
MOMENTS = (0.2, 3.5)
#: Bound on the time from SIGINT to exit.
RETURN_WITHIN = 8.0


def _interrupted_run(folder: Path, delay: float) -> tuple[int | None, str, float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bmdp_mc.cli", "abstract", "small.json", "-o", "out.npz", "--density", "1500",
         "--jobs", "2"],
        cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )
    time.sleep(delay)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=RETURN_WITHIN)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None, "hung", RETURN_WITHIN
    return proc.returncode, err.decode(), time.monotonic() - sent


@pytest.mark.slow
def test_sigint_at_random_moments_exits_130_cleanly(tmp_path):
    (tmp_path / "small.json").write_text(json.dumps(SMALL))
    good = b"previous output, must survive"
    rng = random.Random(21)
    finished = 0
    for _ in range(5):
        (tmp_path / "out.npz").write_bytes(good)
        status, err, took = _interrupted_run(tmp_path, rng.uniform(*MOMENTS))
        assert status is not None, "the command hung after SIGINT"
        assert took < RETURN_WITHIN
        leftovers = sorted(p.name for p in tmp_path.iterdir() if p.name not in ("small.json", "out.npz"))
        assert leftovers == []
        if status == 0:  # the build finished before the signal arrived: the new file is complete
            finished += 1
            assert (tmp_path / "out.npz").read_bytes()[:2] == b"PK"
            continue
        assert (status, err) == (130, "interrupted\n")
        assert (tmp_path / "out.npz").read_bytes() == good
    assert finished < 5, "no run was interrupted: the moments are too late for this machine"


def test_sigint_once_the_command_has_finished_changes_nothing():
    # while Python shuts down (here: an exit handler, where the interrupt used to be raised; later the
    # default action, death by SIGINT) a Ctrl-C interrupts nothing: the status is the command's own
    script = ("import atexit, os, signal, sys, time\n"
              "from bmdp_mc import cli\n"
              "atexit.register(lambda: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.2)))\n"
              "sys.argv = ['bmdp-mc', 'dfa', 'F a']\n"
              "cli.entry()\n")
    done = subprocess.run([sys.executable, "-c", script], env={**os.environ, "PYTHONPATH": str(ROOT)},
                          capture_output=True, timeout=60)
    assert (done.returncode, done.stderr.decode()) == (0, "")
    assert done.stdout.decode().strip()


def _square_or_die(x: int) -> int:
    if x < 0:
        os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's out-of-memory killer would
    return x * x


def test_parallel_map_is_ordered_and_a_killed_worker_is_one_error():
    from bmdp_mc.errors import ResourceError
    from bmdp_mc.parallel import parallel_map

    done = []
    assert parallel_map(_square_or_die, list(range(7)), jobs=2, report=lambda d, t: done.append((d, t))) == [
        x * x for x in range(7)]
    assert done == [(d, 7) for d in range(1, 8)]
    assert parallel_map(_square_or_die, [3], jobs=2) == [9]
    with pytest.raises(ResourceError, match="worker process died"):
        parallel_map(_square_or_die, [1, -1, 2, 3], jobs=2)
