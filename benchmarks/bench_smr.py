"""Benchmark: SMR / BMDP abstraction time and policy time on the warehouse, at one density for both.

Builds the BMDP abstraction (:func:`bmdp_mc.abstraction.build`) and the SMR roadmap
(:func:`bmdp_mc.baselines.smr.build_roadmap`) at the same density, then the phiG and phiS policies of
both (policy time = dfa + product + solve, after one warm-up solve that loads the compiled
kernels), optionally with simulated success rates, and prints a
markdown table: ``python3 benchmarks/bench_smr.py [--density 750] [--samples 20] [--runs 0]``.
The paper's ratios at density 750: abstraction 2.1x, policy 160x (phiG) and 210x (phiS).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bmdp_mc.abstraction import build
from bmdp_mc.baselines.smr import DEFAULT_SAMPLES, build_roadmap, plan_smr, simulate_smr
from bmdp_mc.planning import plan
from bmdp_mc.simulation import simulate
from bmdp_mc.workspace import load_workspace

WAREHOUSE = Path(__file__).resolve().parents[1] / "models" / "warehouse.json"
SPECS = {
    "phiG": "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9",
    "phiS": "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))",
}


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--density", type=float, default=750.0)
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    parser.add_argument("--runs", type=int, default=0, help="simulated runs per method and spec (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    ws = load_workspace(WAREHOUSE)

    abstraction = build(ws, density=args.density)
    plan(abstraction, SPECS["phiS"])  # warm-up: the solver's compiled kernels load on first use
    roadmap = build_roadmap(ws, density=args.density, samples=args.samples, seed=args.seed)
    print(f"warehouse at density {args.density:g}: BMDP {abstraction.num_triangles} triangles, "
          f"{len(abstraction.nodes)} chain nodes; SMR {roadmap.num_points} states, "
          f"{roadmap.num_transitions} transitions ({args.samples} samples per state and control)\n")
    print("| spec | BMDP abstraction (s) | SMR abstraction (s) | ratio | BMDP policy (s) | SMR policy (s) | ratio "
          "| SMR product states | BMDP lower | SMR value | BMDP success | SMR success |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, spec in SPECS.items():
        bmdp = plan(abstraction, spec)
        smr = plan_smr(roadmap, spec)
        success = ["-", "-"]
        if args.runs:
            success = [f"{simulate(abstraction, bmdp, runs=args.runs, seed=args.seed).summary()['success_rate']:.3f}",
                       f"{simulate_smr(smr, triangulation=abstraction.triangulation, runs=args.runs, seed=args.seed).summary()['success_rate']:.3f}"]
        print(f"| {name} | {abstraction.seconds:.1f} | {roadmap.seconds:.1f} | {roadmap.seconds / abstraction.seconds:.1f}x "
              f"| {bmdp.policy_seconds:.3f} | {smr.policy_seconds:.1f} | {smr.policy_seconds / bmdp.policy_seconds:.0f}x "
              f"| {smr.product_states} | {bmdp.pessimistic['lower']:.3f} | {smr.value:.3f} "
              f"| {success[0]} | {success[1]} |")


if __name__ == "__main__":
    main()
