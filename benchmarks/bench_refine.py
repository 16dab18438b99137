"""Refinement until the range at the start closes: the convergence table of phiG and phiS.

    python3 benchmarks/bench_refine.py [--workspace models/warehouse.json] [--density 750]
        [--abstraction FILE] [--until-gap 0.05] [--budget 300] [--cpu-budget S] [--simulate 1000] [--per-round 64]
        [--jobs 2] [--json OUT.json] [--plot OUT.png]

Builds the abstraction (or loads ``--abstraction``), then per task runs ``refine`` from it and prints one
row per round: states, transitions, seconds of the round and in all (wall time, and processor time of
the refinement's processes: on a shared machine the wall time overstates), the pessimistic policy's lower
bound and the optimistic policy's upper bound at the start, their gap, and the simulated success of the
round's pessimistic policy with its Wilson 95 % interval, and whether that interval meets the range.
Last, per task: whether the goals hold (lower >= 0.95 and gap <= 0.05 within the budget).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bmdp_mc.abstraction import build, load  # noqa: E402
from bmdp_mc.abstraction.refinement import PER_ROUND, refine_rounds  # noqa: E402
from bmdp_mc.experiment import SPECS  # noqa: E402
from bmdp_mc.simulation import simulate  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", default=str(ROOT / "models" / "warehouse.json"))
    ap.add_argument("--density", type=float, default=750.0)
    ap.add_argument("--abstraction", help="start from this abstraction file instead of building")
    ap.add_argument("--until-gap", type=float, default=0.05)
    ap.add_argument("--budget", type=float, default=300.0, help="wall seconds of refinement per task")
    ap.add_argument("--cpu-budget", type=float, default=None,
                    help="also stop once the refinement has used this many processor seconds (a shared machine)")
    ap.add_argument("--simulate", type=int, default=1000)
    ap.add_argument("--per-round", type=int, default=PER_ROUND)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", help="write the rows as JSON")
    ap.add_argument("--plot", help="write lower and upper against states (PNG)")
    args = ap.parse_args()

    if args.abstraction:
        A = load(args.abstraction)
        source = args.abstraction
    else:
        t = time.perf_counter()
        A = build(args.workspace, density=args.density, jobs=args.jobs)
        source = f"{args.workspace} at density {args.density:g}, built in {time.perf_counter() - t:.1f} s"
    print(f"# {source}: {A.summary()}; {os.cpu_count()} cores")
    results = {}
    for name, spec in SPECS.items():
        rows = []
        print(f"\n## {name}")
        print(f"{'round':>5} {'states':>7} {'trans.':>8} {'splits':>6} {'s':>6} {'total s':>7} {'cpu s':>7} {'lower':>7} "
              f"{'upper':>7} {'gap':>7} {'success':>7} {'95% Wilson':>16} inside")
        for B, P, row in refine_rounds(A, spec, until_gap=args.until_gap, budget=args.budget,
                                       per_round=args.per_round, jobs=args.jobs):
            r = row.to_json()
            outcome = simulate(B, P, runs=args.simulate, seed=row.round).summary()
            lo, hi = outcome["ci95"]
            r.update(success=outcome["success_rate"], ci95=[lo, hi], inside=hi >= r["lower"] and lo <= r["upper"])
            rows.append(r)
            print(f"{r['round']:>5} {r['states']:>7} {r['transitions']:>8} {r['splits']:>6} {r['seconds']:>6.1f} "
                  f"{r['total_seconds']:>7.1f} {r['total_cpu_seconds']:>7.1f} {r['lower']:>7.4f} {r['upper']:>7.4f} {r['gap']:>7.4f} "
                  f"{r['success']:>7.4f} [{lo:.4f}, {hi:.4f}] {'yes' if r['inside'] else 'NO'}", flush=True)
            if args.cpu_budget is not None and r["total_cpu_seconds"] >= args.cpu_budget:
                break
        last = rows[-1]
        met = last["lower"] >= 0.95 and last["gap"] <= 0.05
        print(f"goal (lower >= 0.95, gap <= 0.05): {'met' if met else 'MISSED'} after {last['total_seconds']:.1f} s "
              f"({last['total_cpu_seconds']:.1f} processor s); "
              f"simulated success inside every round's range: {'yes' if all(r['inside'] for r in rows) else 'NO'}")
        results[name] = rows
    if args.json:
        Path(args.json).write_text(json.dumps({"source": source, "rounds": results}, indent=1))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.6))
        for (name, rows), colour in zip(results.items(), ("tab:blue", "tab:orange")):
            states = [r["states"] for r in rows]
            ax.plot(states, [r["lower"] for r in rows], "o-", color=colour, label=f"{name} lower")
            ax.plot(states, [r["upper"] for r in rows], "s--", color=colour, label=f"{name} upper")
            ax.plot(states, [r["success"] for r in rows], "x", color=colour, label=f"{name} simulated")
        ax.set_xlabel("IMDP states")
        ax.set_ylabel("probability at the start")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
