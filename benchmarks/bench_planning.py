"""Benchmark: policy time (DFA + product + both optimal solves) and simulation speed on an abstraction.

``python3 benchmarks/bench_planning.py [--abstraction FILE | --workspace JSON --density D] [--runs N] [--repeat K]``
prints a markdown table per spec of phiG and phiS: the timing parts of :func:`bmdp_mc.plan` (median of
``--repeat`` plans after one warm-up plan) and the wall time and steps per second of ``--runs``
simulated runs of the pessimistic policy. Timings are wall-clock and noisy on a shared machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

from bmdp_mc.abstraction import build, load
from bmdp_mc.experiment import SPECS
from bmdp_mc.planning import plan
from bmdp_mc.simulation import simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--abstraction", help="abstraction file (default: build from --workspace)")
    parser.add_argument("--workspace", default="models/warehouse.json")
    parser.add_argument("--density", type=float, default=100.0)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    A = load(args.abstraction) if args.abstraction else build(args.workspace, density=args.density)
    print(f"abstraction: {A.summary()}\n")
    print("| spec | product states | dfa (s) | product (s) | solve (s) | policy time (s) | sim wall (s) | "
          "success | robot steps / s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, spec in SPECS.items():
        plan(A, spec)  # warm-up: parser and compiled kernels
        plans = [plan(A, spec) for _ in range(args.repeat)]
        med = {k: statistics.median(p.seconds[k] for p in plans) for k in ("dfa", "product", "solve")}
        t0 = time.perf_counter()
        out = simulate(A, plans[0], runs=args.runs, seed=0)
        wall = time.perf_counter() - t0
        steps = float(out.time.sum() / out.dt)
        print(f"| {name} | {plans[0].product.num_states} | {med['dfa']:.4f} | {med['product']:.4f} | "
              f"{med['solve']:.4f} | {sum(med.values()):.4f} | {wall:.1f} | "
              f"{out.successes / out.runs:.3f} | {steps / wall:.3g} |")


if __name__ == "__main__":
    main()
