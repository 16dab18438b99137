"""Benchmark: the iMDP baseline on the warehouse, phiG and phiS, for a few wall-clock budgets.

Per budget and spec: interior and boundary samples reached, rounds, the iMDP value at the start (the
discounted estimate ``E[exp(-rate T) 1{accept}]``), and the simulated success rate with its Wilson 95 %
interval and the mean time of the successful runs, with the main job's simulator. Prints a markdown
table: ``python3 benchmarks/bench_imdp.py [--seconds 15 60] [--runs 200] [--seed 0]``. The paper's
iMDP, after four hours: 0.899 (phiG) and 0.971 (phiS).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bmdp_mc.baselines.imdp_sampling import run_imdp, simulate_imdp
from bmdp_mc.triangulation import triangulate
from bmdp_mc.workspace import load_workspace

WAREHOUSE = Path(__file__).resolve().parents[1] / "models" / "warehouse.json"
SPECS = {
    "phiG": "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9",
    "phiS": "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))",
}


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, nargs="+", default=[15.0, 60.0], help="wall-clock budgets")
    parser.add_argument("--runs", type=int, default=200, help="simulated runs per budget and spec")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    ws = load_workspace(WAREHOUSE)
    tri = triangulate(ws)
    print(f"warehouse, free area {ws.free.area:g}: density cap 750 = {int(750 * ws.free.area)} samples\n")
    print("| spec | budget (s) | time (s) | samples | boundary | rounds | value | success | 95 % CI | mean time (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for seconds in args.seconds:
        for name, spec in SPECS.items():
            policy = run_imdp(ws, spec, seconds=seconds, seed=args.seed)
            s = simulate_imdp(policy, triangulation=tri, runs=args.runs, seed=args.seed).summary()
            lo, hi = s["ci95"]
            mean_time = f"{s['mean_time']:.1f}" if s["mean_time"] is not None else "-"
            print(f"| {name} | {seconds:g} | {policy.seconds:.1f} | {policy.num_points} | {policy.boundary} "
                  f"| {policy.rounds} | {policy.start_value():.3f} | {s['success_rate']:.3f} | [{lo:.3f}, {hi:.3f}] "
                  f"| {mean_time} |", flush=True)


if __name__ == "__main__":
    main()
