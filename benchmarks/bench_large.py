"""Benchmark of large warehouses: build on the process pool and on a Dask LocalCluster, side by side.

Usage: ``python3 benchmarks/bench_large.py [--sizes 20 50 100] [--seed 1] [--schedulers pool local]
[--workers 2] [--runs 100] [--density 750] [--out DIR] [--build-only SIZE ...]``

Per size the map is ``models/warehouse.json`` at 20 and ``bmdp-mc workspace warehouse --size N --seed S``
otherwise. Per (size, scheduler) one fresh Python process builds the abstraction (``pool``:
``jobs=workers``; ``local``: a LocalCluster of ``workers`` processes with one thread each, its start-up
included in the wall time), saves it, loads it back, plans phiG and phiS and simulates ``runs`` runs
of each pessimistic policy (not for the ``--build-only`` sizes). Reported: triangles, chain nodes,
transitions, build wall and CPU time (all processes), the build's peak RSS in the main process and in
the largest worker, the main process's peak over the whole row (with saving, loading and the plans), file
size, load time, per task the policy time (DFA, product and both optimal solves, after a
warm-up plan that loads the LTL parser and the compiled kernels, as the main job does) and the whole
plan's (with the evaluation of the fixed policies), the pessimistic lower bound at the start and the
simulated success rate. Prints a Markdown table; the raw rows go to ``DIR/bench_large.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = r"""
import json, os, resource, sys, time
from bmdp_mc.abstraction import build, load
from bmdp_mc.experiment import SPECS
from bmdp_mc.planning import plan
from bmdp_mc.simulation import simulate

workspace, scheduler, workers, runs, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
density, planned = float(sys.argv[6]), sys.argv[7] == "plan"


def usage():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime, r.ru_maxrss / 1024


if __name__ == "__main__":
    started = time.perf_counter()
    if scheduler == "local":
        from distributed import Client, LocalCluster
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
                Client(cluster) as client:
            a = build(workspace, density=density, client=client)
            seen = client.run(usage)
        worker_cpu = sum(c for c, _ in seen.values())
        worker_rss = max(m for _, m in seen.values())
    else:
        a = build(workspace, density=density, jobs=workers)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        worker_cpu, worker_rss = kids.ru_utime + kids.ru_stime, kids.ru_maxrss / 1024
    wall = time.perf_counter() - started
    main_cpu, build_rss = usage()  # the build's peak, before saving and loading the file
    a.save(out)
    t = time.perf_counter()
    a = load(out)
    load_seconds = time.perf_counter() - t
    row = {"triangles": a.num_triangles, "nodes": int(a.nodes.shape[0]), "transitions": a.imdp.num_transitions,
           "wall": wall, "cpu": main_cpu + worker_cpu, "file_mb": os.path.getsize(out) / 2**20,
           "load": load_seconds}
    if planned:  # the LTL parser and the compiled kernels loaded outside the timed plans, as in the main job
        plan(a, f"F {a.triangulation.region_names[0]}", kernels="numba")
    for index, (name, spec) in enumerate(SPECS.items() if planned else ()):
        t = time.perf_counter()
        result = plan(a, spec, kernels="numba")
        row[f"{name}_plan"] = time.perf_counter() - t
        row[f"{name}_policy"] = result.policy_seconds
        row[f"{name}_lower"] = result.pessimistic["lower"]
        row[f"{name}_success"] = simulate(a, result, runs=runs, seed=index).summary()["success_rate"]
    row["rss_main_mb"], row["rss_worker_mb"] = build_rss, worker_rss
    row["rss_total_mb"] = usage()[1]
    print(json.dumps(row))
"""


def measure(workspace: Path, scheduler: str, workers: int, runs: int, out: Path, density: float,
            planned: bool = True) -> dict:
    """One build, load, and (``planned``) plans and simulations in a fresh interpreter; returns its measurements."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", _RUN, str(workspace), scheduler, str(workers), str(runs), str(out),
                           str(density), "plan" if planned else "build"],
                          check=True, capture_output=True, text=True, cwd=ROOT, env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


def workspace_file(size: int, seed: int, folder: Path) -> Path:
    """The bundled warehouse at size 20, else a generated one in ``folder``."""
    if size == 20:
        return ROOT / "models" / "warehouse.json"
    path = folder / f"warehouse_{size}_seed{seed}.json"
    subprocess.run([sys.executable, "-m", "bmdp_mc.cli", "workspace", "warehouse", "--size", str(size), "--seed",
                    str(seed), "-o", str(path)], check=True, capture_output=True, cwd=ROOT,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--schedulers", nargs="+", choices=("pool", "local"), default=["pool", "local"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--density", type=float, default=750.0)
    parser.add_argument("--out", type=Path, default=Path("bench-large"))
    parser.add_argument("--build-only", type=int, nargs="*", default=[], metavar="SIZE",
                        help="sizes only built and loaded, not planned (maps whose plans exceed this machine's memory)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    print("| size | scheduler | workers | triangles | chain nodes | transitions | build wall s | CPU s "
          "| build peak RSS main / worker MB | row peak RSS MB | file MB | load s | phiG policy / plan s | phiG lower | phiG success "
          "| phiS policy / plan s | phiS lower | phiS success |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for size in args.sizes:
        ws = workspace_file(size, args.seed, args.out)
        for scheduler in args.schedulers:
            planned = size not in args.build_only
            r = measure(ws, scheduler, args.workers, args.runs, args.out / f"{size}-{scheduler}.npz", args.density,
                        planned)
            rows.append({"size": size, "scheduler": scheduler, "workers": args.workers, **r})
            tasks = "".join(f" {r[f'{n}_policy']:.2f} / {r[f'{n}_plan']:.1f} | {r[f'{n}_lower']:.4f} | "
                            f"{r[f'{n}_success']:.3f} |" if planned else " - | - | - |" for n in ("phiG", "phiS"))
            print(f"| {size} | {scheduler} | {args.workers} | {r['triangles']} | {r['nodes']} | {r['transitions']} | "
                  f"{r['wall']:.1f} | {r['cpu']:.1f} | {r['rss_main_mb']:.0f} / {r['rss_worker_mb']:.0f} | {r['rss_total_mb']:.0f} | "
                  f"{r['file_mb']:.1f} | {r['load']:.2f} |{tasks}", flush=True)
    (args.out / "bench_large.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
