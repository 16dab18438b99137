"""The entry-state abstraction against the per-triangle construction it replaced, side by side in one run.

    python3 benchmarks/bench_bounds.py [--workspace models/warehouse.json] [--runs 1000] [--pairs 200]
        [--paths 2000] [--baseline 19f01fc] [--jobs 2] [--specs warehouse|warehouse_2x2]

For each construction: abstraction time, per spec the policy time (median of 3 plans after a warm-up),
the pessimistic policy's range ``[lower, upper]`` at the start, its simulated success (Wilson 95 %), and
the Monte Carlo check of the intervals at entry points (points ``delta`` inside a random edge with a free
neighbour for the new construction; 1e-3 inside for the old one, whose intervals are per triangle) and at
interior points. The baseline runs from a temporary git worktree of ``--baseline`` in a subprocess.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SPECS = {
    "warehouse": {
        "phiG": "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9",
        "phiS": "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))",
    },
    "warehouse_2x2": {
        "phiG": "(!p9_11 U (p1_00|p3_00)) & (!p9_11 U (p2_00|p4_00)) & (!p9_11 U (p5_00|p6_00|p7_00|p8_00)) & F p9_11",
        "phiS": "F((p1_00|p3_00) & X F((p2_00|p4_00) & X F((p5_00|p6_00|p7_00|p8_00) & X F p9_11)))",
    },
}

#: Measures one construction; run with the construction's tree first on sys.path. Prints one JSON line.
MEASURE = r'''
import json, sys, time
import numpy as np
from bmdp_mc.abstraction import build
from bmdp_mc.planning import plan
from bmdp_mc.simulation import simulate, wilson
from bmdp_mc.abstraction.montecarlo import simulate_local_exits, edge_frames

workspace, specs, runs, pairs, paths, jobs, seed = json.loads(sys.argv[1])
out = {}
t = time.perf_counter()
A = build(workspace, jobs=jobs)
out["abstraction_seconds"] = time.perf_counter() - t
out["states"] = int(A.imdp.num_states)
out["transitions"] = int(A.imdp.num_transitions)
new = hasattr(A, "states")
first = A.triangulation.region_names[0]
plan(A, f"F {first}", kernels="numba")
for name, spec in specs.items():
    plans = [plan(A, spec, kernels="numba") for _ in range(3)]
    p = plans[-1]
    o = simulate(A, p, runs=runs, seed=seed).summary()
    out[name] = {"policy_seconds": float(np.median([x.policy_seconds for x in plans])),
                 "lower": p.pessimistic["lower"], "upper": p.pessimistic["upper"],
                 "success": o["success_rate"], "ci95": o["ci95"]}
    if new:
        out[name]["bounded"] = p.bounded["lower"]
if new:
    from bmdp_mc.abstraction.validate import validate
    r = validate(A, pairs=pairs, paths=paths, seed=seed)
    out["entry_share"], out["interior_share"] = r.share_inside_entry, r.share_inside_interior
    out["entry_checks"], out["interior_checks"] = r.checks_entry, r.checks_interior
    out["max_excess"] = r.max_excess
else:
    from bmdp_mc.abstraction.validate import validate
    from bmdp_mc.abstraction.intervals import successors_of
    rng = np.random.default_rng(seed)
    inside = []
    excess = 0.0
    qs = [q for q in range(A.num_triangles) if A.actions(q)]
    for _ in range(pairs):
        q = int(rng.choice(qs))
        nb = A.triangulation.neighbors[q]
        edges = [k for k in range(3) if nb[k] >= 0]
        k = edges[int(rng.integers(len(edges)))]
        a0, a1 = A.triangles[q, k], A.triangles[q, (k + 1) % 3]
        length = float(np.hypot(*(a1 - a0)))
        if length < 0.25:
            continue
        u = (a1 - a0) / length
        x = a0 + rng.uniform(0.1, length - 0.1) * u + 1e-3 * np.array([-u[1], u[0]])
        action = A.actions(q)[int(rng.integers(len(A.actions(q))))]
        s = simulate_local_exits(A.triangles[q], lambda y: A.control(q, action, y), np.repeat(x[None], paths, 0),
                                 sigma=float(A.workspace.robot.sigma), dt=1e-3, rng=rng)
        succ = successors_of(nb, A.failure)[s.edge[s.edge >= 0]]
        iv = A.intervals(q, action)
        for t_ in set(iv) | set(succ.tolist()):
            f = float(np.mean(succ == t_))
            lo, hi = iv.get(t_, (0.0, 0.0))
            pp = (f * len(succ) + 2) / (len(succ) + 4)
            se = (pp * (1 - pp) / len(succ)) ** 0.5
            inside.append(lo - 3 * se <= f <= hi + 3 * se)
            excess = max(excess, lo - f, f - hi)
    r = validate(A, pairs=pairs, paths=paths, seed=seed)
    out["entry_share"], out["interior_share"] = float(np.mean(inside)), r.share_inside
    out["entry_checks"], out["interior_checks"] = len(inside), r.checks
    out["max_excess"] = excess
print(json.dumps(out))
'''


def measure(tree: Path, args: argparse.Namespace, specs: dict) -> dict:
    """Run :data:`MEASURE` with ``tree`` first on the import path."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    payload = json.dumps([str(Path(args.workspace).resolve()), specs, args.runs, args.pairs, args.paths, args.jobs,
                          args.seed])
    done = subprocess.run([sys.executable, "-c", MEASURE, payload], env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"measurement in {tree} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", default=str(ROOT / "models" / "warehouse.json"))
    parser.add_argument("--specs", choices=sorted(SPECS), default=None, help="task set (default: by map name)")
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--pairs", type=int, default=200)
    parser.add_argument("--paths", type=int, default=2000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline", default="19f01fc", help="git revision of the per-triangle construction")
    args = parser.parse_args()
    key = args.specs or ("warehouse_2x2" if "2x2" in Path(args.workspace).name else "warehouse")
    specs = SPECS[key]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp) / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old_tree), args.baseline],
                       check=True)
        try:
            old = measure(old_tree, args, specs)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    new = measure(ROOT, args, specs)
    rows = [("abstraction time (s)", "abstraction_seconds", ".2f"), ("states", "states", "d"),
            ("transitions", "transitions", "d")]
    print(f"{Path(args.workspace).name}, {os.cpu_count()} cores, {args.jobs} jobs, {args.runs} runs, "
          f"{args.pairs} pairs x {args.paths} paths (python3 benchmarks/bench_bounds.py)")
    print(f"| measure | per triangle ({args.baseline}) | entry states | new / old |")
    print("|---|---:|---:|---:|")
    for label, k, fmt in rows:
        ratio = new[k] / old[k] if old[k] else float("nan")
        print(f"| {label} | {old[k]:{fmt}} | {new[k]:{fmt}} | {ratio:.2f} |")
    for name in specs:
        o, n = old[name], new[name]
        print(f"| {name} policy time (s) | {o['policy_seconds']:.4f} | {n['policy_seconds']:.4f} | "
              f"{n['policy_seconds'] / o['policy_seconds']:.2f} |")
        print(f"| {name} [lower, upper] at start | [{o['lower']:.3g}, {o['upper']:.4g}] | "
              f"[{n['lower']:.4f}, {n['upper']:.4f}] | |")
        print(f"| {name} lower within 1000 steps | - | {n['bounded']:.4f} | |")
        print(f"| {name} success (Wilson 95 %) | {o['success']:.3f} [{o['ci95'][0]:.3f}, {o['ci95'][1]:.3f}] | "
              f"{n['success']:.3f} [{n['ci95'][0]:.3f}, {n['ci95'][1]:.3f}] | |")
    print(f"| entry starts inside +- 3 se | {old['entry_share']:.2%} of {old['entry_checks']} | "
          f"{new['entry_share']:.2%} of {new['entry_checks']} | |")
    print(f"| interior starts inside +- 3 se | {old['interior_share']:.2%} of {old['interior_checks']} | "
          f"{new['interior_share']:.2%} of {new['interior_checks']} | |")
    print(f"| largest excess over [lo, hi] | {old['max_excess']:.3f} | {new['max_excess']:.3f} | |")
    print(f"({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
