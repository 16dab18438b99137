"""Benchmark: build and solve the product of random interval MDPs with the DFA of phiG.

phiG = (!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9, on random graph-preserving
IMDPs of 10^4 and 10^5 states (2 actions, 5 successors each, labels p1..p9 on 5 % of the states each).
Prints a markdown table: ``python3 benchmarks/bench_product.py [--sizes 10000 100000] [--storm]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bmdp_mc.imdp import IMDP
from bmdp_mc.ltl import to_dfa
from bmdp_mc.product import ACCEPT_LABEL, build_product
from bmdp_mc.solvers import Problem, Storm, solve

PHI_G = '(!"p9" U ("p1"|"p3")) & (!"p9" U ("p2"|"p4")) & (!"p9" U ("p5"|"p6"|"p7"|"p8")) & F "p9"'


def random_imdp(n: int, *, actions: int = 2, successors: int = 5, density: float = 0.05, seed: int = 0) -> IMDP:
    """A random graph-preserving IMDP with labels p1..p9, each on about ``density`` of the states."""
    rng = np.random.default_rng(seed)
    m, k = n * actions, successors
    gaps = rng.integers(1, n // k, size=(m, k))  # distinct successors: a random start plus increasing offsets
    succ = np.sort((rng.integers(n, size=(m, 1)) + np.cumsum(gaps, axis=1)) % n, axis=1)
    p = rng.dirichlet(np.ones(k), size=m)
    labels = {f"p{i}": rng.random(n) < density for i in range(1, 10)}
    return IMDP(
        choice_offsets=np.arange(0, m + 1, actions),
        branch_offsets=np.arange(0, m * k + 1, k),
        successors=succ.ravel(),
        lower=(0.9 * p).ravel(),
        upper=np.minimum(1.0, 1.1 * p).ravel(),
        action_names=tuple(f"a{j}" for j in range(actions)),
        choice_actions=np.tile(np.arange(actions), n),
        labels=labels,
        initial=0,
    )


def run(n: int, *, storm: bool) -> dict[str, object]:
    """Times of DFA, product build and solves for one model size."""
    model = random_imdp(n)
    t0 = time.perf_counter()
    dfa = to_dfa(PHI_G)
    t1 = time.perf_counter()
    product = build_product(model, dfa)
    t2 = time.perf_counter()
    target = product.imdp.labels[ACCEPT_LABEL]
    sol = solve(Problem.reach(product.imdp, target))
    t3 = time.perf_counter()
    row: dict[str, object] = {
        "states": n,
        "transitions": model.num_transitions,
        "dfa_states": dfa.num_states,
        "product_states": product.num_states,
        "product_transitions": product.imdp.num_transitions,
        "dfa_s": t1 - t0,
        "build_s": t2 - t1,
        "solve_s": t3 - t2,
        "iterations": sol.iterations,
        "pmax": float(sol.values[product.initial]),
    }
    if storm:
        t4 = time.perf_counter()
        values = solve(Problem.reach(product.imdp, target), Storm()).values
        row["storm_s"] = time.perf_counter() - t4
        row["storm_pmax"] = float(values[product.initial])
    return row


def markdown(rows: list[dict[str, object]]) -> str:
    """The rows as a markdown table."""
    cols = list(rows[0])
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else f"{v:,}" if isinstance(v, (int, np.integer)) else str(v)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--storm", action="store_true", help="also solve the product with Storm")
    args = parser.parse_args()
    print(markdown([run(n, storm=args.storm) for n in args.sizes]))


if __name__ == "__main__":
    main()
