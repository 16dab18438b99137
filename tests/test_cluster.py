"""Builds on a Dask cluster: bitwise the same as the process pool, on a LocalCluster in this process and
on a scheduler and two workers started as separate processes (``dask scheduler``, ``dask worker
tcp://127.0.0.1:PORT``, the protocol of a real cluster) through ``bmdp-mc abstract --scheduler``;
errors of the cluster path are one line; Ctrl-C stops a cluster build cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bmdp_mc.abstraction import build, load
from bmdp_mc.abstraction.build import AbstractionError
from bmdp_mc.cli import main
from bmdp_mc.errors import ClusterError, ResourceError
from conftest import SMALL

distributed = pytest.importorskip("distributed")
import cloudpickle  # noqa: E402  (installed with distributed)
import dask  # noqa: E402

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module

ROOT = Path(__file__).resolve().parents[1]
DENSITY = 300  # SMALL at this density: 60 triangles, 3 batches, a few seconds


def _same_abstraction(a, b) -> None:
    """Every array of the two abstractions bitwise equal, and the options."""
    for name in ("choice_offsets", "branch_offsets", "successors", "lower", "upper", "choice_actions"):
        assert np.array_equal(getattr(a.imdp, name), getattr(b.imdp, name)), name
    for name in ("node_offsets", "nodes", "choice_edge", "choice_node_offsets", "policy"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("triangle", "edge", "segment", "span", "first"):
        assert np.array_equal(getattr(a.states, name), getattr(b.states, name)), name
    assert a.options == b.options and a.start_triangle == b.start_triangle


@pytest.fixture(scope="module")
def workspace_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cluster") / "small.json"
    path.write_text(json.dumps(SMALL))
    return path


@pytest.fixture(scope="module")
def pool_build(workspace_file):
    """The process-pool build (two processes) the cluster builds must reproduce."""
    return build(workspace_file, density=DENSITY, jobs=2)


@pytest.fixture(scope="module")
def local_client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        yield client


def test_local_cluster_build_is_bitwise_the_pool_build(local_client, workspace_file, pool_build):
    seen = []
    built = build(workspace_file, density=DENSITY, client=local_client, progress=lambda d, n: seen.append((d, n)))
    _same_abstraction(built, pool_build)
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert len(local_client.nthreads()) == 2


def test_build_takes_jobs_or_a_client_not_both(local_client, workspace_file):
    with pytest.raises(AbstractionError, match="not both"):
        build(workspace_file, density=DENSITY, jobs=2, client=local_client)


def _fails_on_two(x: int) -> int:
    if x == 2:
        raise AbstractionError("triangle 2 holds no chain node")
    time.sleep(0.05)
    return 10 * x


def test_a_task_error_keeps_its_type_and_results_keep_task_order(local_client):
    from bmdp_mc.cluster import dask_map

    assert dask_map(local_client, _times_ten, list(range(7))) == [0, 10, 20, 30, 40, 50, 60]
    with pytest.raises(AbstractionError, match="triangle 2 holds no chain node"):
        dask_map(local_client, _fails_on_two, list(range(6)))


def _times_ten(x: int) -> int:
    return 10 * x


def test_tasks_the_cluster_cancels_are_a_cluster_error(local_client):
    import threading

    from bmdp_mc.cluster import dask_map

    def cancel_everything():
        time.sleep(1.0)
        local_client.cancel([distributed.Future(k, local_client) for k in list(local_client.futures)], reason="gone")

    threading.Thread(target=cancel_everything, daemon=True).start()
    with pytest.raises(ClusterError, match="the Dask cluster cancelled a task .*reason: gone"):
        dask_map(local_client, lambda x: time.sleep(0.5) or x, list(range(20)))


def test_a_worker_that_dies_is_a_resource_error():
    from bmdp_mc.cluster import dask_map

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            distributed.Client(cluster, set_as_default=False) as client:
        with pytest.raises(ResourceError, match="Dask workers died"):
            dask_map(client, lambda _: os._exit(1), [0, 1])


class _Workers:
    """A stand-in client whose workers report the given environments."""

    def __init__(self, found):
        self.found = found

    def run(self, fn, on_error):
        return self.found


def test_workers_with_other_versions_or_without_bmdp_mc_are_refused():
    from bmdp_mc.cluster import check_workers, environment

    here = environment()
    check_workers(_Workers({"tcp://a:1": dict(here)}))
    with pytest.raises(ClusterError, match=r"tcp://b:2 differs from this machine \(numpy 0.1 there"):
        check_workers(_Workers({"tcp://a:1": dict(here), "tcp://b:2": {**here, "numpy": "0.1"}}))
    with pytest.raises(ClusterError, match="tcp://c:3 cannot run bmdp_mc .ModuleNotFoundError: No module named"):
        check_workers(_Workers({"tcp://c:3": ModuleNotFoundError("No module named 'bmdp_mc'\n more")}))


def test_cluster_errors_are_one_line(workspace_file, tmp_path, capsys, monkeypatch):
    import bmdp_mc.cluster as cluster

    out = str(tmp_path / "a.npz")
    monkeypatch.setattr(cluster, "CONNECT_SECONDS", 0.5)
    assert main(["abstract", str(workspace_file), "-o", out, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=":0") as empty:
        monkeypatch.setattr(cluster, "WORKER_SECONDS", 0.5)
        assert main(["abstract", str(workspace_file), "-o", out, "--scheduler", empty.scheduler_address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"no Dask worker joined the scheduler at {empty.scheduler_address}" in err
    monkeypatch.setitem(sys.modules, "distributed", None)  # not installed
    assert main(["abstract", str(workspace_file), "-o", out, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs dask.distributed, which is not installed: pip install 'bmdp_mc[cluster]'" in err
    assert not Path(out).exists()


# ------------------------------------------------------------------ a scheduler and workers as processes
def _dask(*args: str, log: Path) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    if not exe.exists():
        pytest.skip("no dask command next to this Python")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    with open(log, "wb") as f:
        return subprocess.Popen([str(exe), *args], stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """``dask scheduler`` on a free localhost port and two ``dask worker`` processes; yields its address."""
    d = tmp_path_factory.mktemp("dask")
    info = d / "scheduler.json"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(info),
                   log=d / "scheduler.log")]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            assert time.monotonic() < deadline and procs[0].poll() is None, (d / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs += [_dask("worker", address, "--nthreads", "1", "--no-dashboard", log=d / f"worker{i}.log")
                  for i in range(2)]
        with distributed.Client(address, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def test_cli_build_on_scheduler_and_two_worker_processes_is_bitwise_the_pool_build(
        scheduler, workspace_file, pool_build, tmp_path, capsys):
    out = tmp_path / "cluster.npz"
    assert main(["abstract", str(workspace_file), "-o", str(out), "--density", str(DENSITY),
                 "--scheduler", scheduler]) == 0
    assert capsys.readouterr().out.startswith(f"{out}: 60 triangles")
    _same_abstraction(load(out), pool_build)
    with distributed.Client(scheduler, set_as_default=False) as client:
        assert len(client.nthreads()) == 2  # both workers took part and are still there


def test_ctrl_c_during_a_cluster_build_exits_130_and_leaves_the_cluster_idle(scheduler, workspace_file, tmp_path):
    previous = b"previous output, must survive"
    (tmp_path / "out.npz").write_bytes(previous)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bmdp_mc.cli", "abstract", str(workspace_file), "-o", "out.npz", "--density", "1500",
         "--scheduler", scheduler],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )
    with distributed.Client(scheduler, set_as_default=False) as client:
        deadline = time.monotonic() + 60
        while not any(client.processing().values()):  # connected, checked the workers, building
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 130 and err.decode() == "interrupted\n"
    assert (tmp_path / "out.npz").read_bytes() == previous
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]
    with distributed.Client(scheduler, set_as_default=False) as client:
        deadline = time.monotonic() + 20
        while any(client.processing().values()):
            assert time.monotonic() < deadline, "tasks of the interrupted build are still running"
            time.sleep(0.2)
        assert len(client.nthreads()) == 2
