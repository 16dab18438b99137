"""Benchmark: export time of every format, on the warehouse phiG product and on a random 10^5-state IMDP.

``python3 benchmarks/bench_export.py [--abstraction PATH] [--sizes 100000] [--all-formats] [--storm]``

* the warehouse product: the abstraction of ``models/warehouse.json`` at its default options (built once
  and cached at ``--abstraction``, default ``/tmp/bmdp_mc_bench_warehouse.npz``), times the DFA of
  phiG; exported in all five formats;
* random IMDPs of ``--sizes`` states (5 choices, 4 successors): UMB only unless ``--all-formats``.

``--storm`` also times Storm loading the DRN and UMB files. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import numpy as np

from bmdp_mc.imdp import IMDP
from bmdp_mc.io import FORMATS, export

PHI_G = "(!p9 U (p1 | p3)) & (!p9 U (p2 | p4)) & (!p9 U (p5 | p6 | p7 | p8)) & F p9"
WAREHOUSE = Path(__file__).resolve().parents[1] / "models" / "warehouse.json"
SUFFIX = {"prism": ".prism", "explicit": ".tra", "drn": ".drn", "umb": ".umb", "bmdp-tool": ".txt"}


def random_imdp(n: int, *, choices: int = 5, successors: int = 4, seed: int = 0) -> IMDP:
    """A random IMDP: ``choices`` choices per state, ``successors`` distinct successors per choice,
    intervals ``[0.9 p, min(1, 1.1 p)]`` around a random distribution ``p``; label ``goal`` on 1 %."""
    rng = np.random.default_rng(seed)
    m, k = n * choices, successors
    gaps = rng.integers(1, max(2, n // k), size=(m, k))
    succ = np.sort((rng.integers(n, size=(m, 1)) + np.cumsum(gaps, axis=1)) % n, axis=1)
    p = rng.dirichlet(np.ones(k), size=m)
    return IMDP(
        choice_offsets=np.arange(0, m + 1, choices),
        branch_offsets=np.arange(0, m * k + 1, k),
        successors=succ.ravel(),
        lower=(0.9 * p).ravel(),
        upper=np.minimum(1.0, 1.1 * p).ravel(),
        action_names=tuple(f"a{j}" for j in range(choices)),
        choice_actions=np.tile(np.arange(choices), n),
        labels={"goal": rng.random(n) < 0.01},
    )


def warehouse_product(cache: Path) -> IMDP:
    """The phiG product of the warehouse abstraction (built and cached on first use)."""
    from bmdp_mc.abstraction import build, load
    from bmdp_mc.product import product_for_formula

    if not cache.exists():
        build(WAREHOUSE).save(cache)
    return product_for_formula(load(cache).imdp, PHI_G).imdp


def time_exports(name: str, model: IMDP, formats, out: Path, storm: bool) -> list[dict]:
    rows = []
    for fmt in formats:
        path = out / f"{name}{SUFFIX[fmt]}"
        start = time.perf_counter()
        written = export(model, path, fmt)
        seconds = time.perf_counter() - start
        row = {"model": name, "states": model.num_states, "transitions": model.num_transitions, "format": fmt,
               "seconds": seconds, "MB": sum(p.stat().st_size for p in written) / 1e6, "storm_load": None}
        if storm and fmt in ("drn", "umb"):
            from bmdp_mc.io.stormpy_models import import_stormpy

            sp = import_stormpy()
            start = time.perf_counter()
            if fmt == "drn":
                sp.build_model_from_drn[sp.Interval](str(path), options=sp.io.DirectEncodingParserOptions())
            else:
                sp.build_model_from_umb(str(path), options=sp.io.UmbImportOptions())
            row["storm_load"] = time.perf_counter() - start
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--abstraction", type=Path, default=Path(tempfile.gettempdir()) / "bmdp_mc_bench_warehouse.npz")
    parser.add_argument("--sizes", type=int, nargs="*", default=[100_000])
    parser.add_argument("--all-formats", action="store_true", help="all formats for the random models too")
    parser.add_argument("--storm", action="store_true", help="also time Storm loading DRN and UMB")
    args = parser.parse_args()
    logging.getLogger("bmdp_mc.io").setLevel(logging.ERROR)  # the zero-lower-bound warning
    rows = []
    with tempfile.TemporaryDirectory(prefix="bmdp_mc_bench_") as tmp:
        out = Path(tmp)
        rows += time_exports("warehouse-phiG", warehouse_product(args.abstraction), FORMATS, out, args.storm)
        for n in args.sizes:
            formats = FORMATS if args.all_formats else ("umb",)
            rows += time_exports(f"random-{n}", random_imdp(n), formats, out, args.storm)
    print("| model | states | transitions | format | export s | size MB | Storm load s |")
    print("|---|---:|---:|---|---:|---:|---:|")
    for r in rows:
        load = "" if r["storm_load"] is None else f"{r['storm_load']:.3f}"
        print(f"| {r['model']} | {r['states']} | {r['transitions']} | {r['format']} | {r['seconds']:.3f} "
              f"| {r['MB']:.1f} | {load} |")
    total = sum(r["seconds"] for r in rows if r["model"] == "warehouse-phiG")
    print(f"\nwarehouse-phiG, all five formats: {total:.3f} s")


if __name__ == "__main__":
    main()
