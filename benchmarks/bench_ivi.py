"""Native interval value iteration vs Storm's robust value iteration on random IMDPs.

    python benchmarks/bench_ivi.py [--sizes 1000 10000 100000] [--precision 1e-6] [--absolute] [--repeat 1]

Each model: ``random_imdp(n, choices=5, successors=2, exits=0.3)``, i.e. ~5 choices per state and ~4
successors per choice (two random states, one goal and one trap state), no state of value 0 or 1, so
both solvers iterate. Both solve ``Pmax=? [F "goal"]`` at the same precision, relative by default
(Storm: value iteration with ``precision`` and ``relative_termination_criterion``, a stopping threshold
on the change of one sweep; native: interval iteration, whose values are certified within the
precision), in the same run, ROBUST (native ``nature="min"``) and COOPERATIVE (``nature="max"``). Storm's model is built in
memory (``SparseMatrixBuilder[Interval]``); its build time is reported separately from its solve time.
Native times include the qualitative precomputation and policy extraction; both sides are warmed up
first (numba's compiled-kernel cache, Storm's first call). Prints a markdown table; the error columns are
each solver's largest relative distance to a reference value certified within 1e-10 relative.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from bmdp_mc.solvers import IVI, Problem, solve
from bmdp_mc.solvers import _kernels
from bmdp_mc.solvers._random import random_imdp


def storm_model(model, labels):
    """The IMDP as a stormpy ``SparseMdp[Interval]``, built in memory."""
    import stormpy

    n, m, t = model.num_states, model.num_choices, model.num_transitions
    builder = stormpy.datastructures.SparseMatrixBuilder[stormpy.Interval](
        rows=m, columns=n, entries=t, force_dimensions=True, has_custom_row_grouping=True, row_groups=n
    )
    rows = np.repeat(np.arange(m), np.diff(model.branch_offsets))
    values = [stormpy.Interval(a, b) for a, b in zip(model.lower.tolist(), model.upper.tolist())]
    builder.add_next_values(rows.tolist(), model.successors.tolist(), values, model.choice_offsets[:-1].tolist())
    labeling = stormpy.models.StateLabeling(n)
    for name, mask in {**labels, "init": np.eye(1, n, model.initial, dtype=bool)[0]}.items():
        labeling.add_label(name)
        for s in np.flatnonzero(mask):
            labeling.add_label_to_state(name, int(s))
    components = stormpy.models.SparseModelComponents[stormpy.Interval](
        transition_matrix=builder.build(), state_labeling=labeling
    )
    return stormpy.models.SparseMdp[stormpy.Interval](components)


def storm_solve(smodel, formula: str, mode: str, tolerance: float, relative: bool = True):
    import stormpy

    env = stormpy.Environment()
    mm = env.solver().min_max()
    mm.method = type(mm.method).VALUE_ITERATION
    mm.precision = stormpy.Rational(tolerance)
    mm.relative_termination_criterion = relative
    prop = stormpy.parse_properties(formula)[0]
    resolution = getattr(stormpy.UncertaintyResolutionMode, mode)
    t0 = time.perf_counter()
    result = stormpy.model_checking(smodel, prop, uncertainty_resolution_mode=resolution, environment=env)
    seconds = time.perf_counter() - t0
    return np.asarray(result.get_value_vector()), seconds


def relative_error(values: np.ndarray, ref: np.ndarray) -> float:
    """Largest ``|values - ref| / ref`` (inf where ``ref`` is 0 and ``values`` is not)."""
    diff = np.abs(values - ref)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(diff == 0, 0.0, diff / ref)
    return float(np.max(rel))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--precision", type=float, default=1e-6)
    ap.add_argument("--absolute", action="store_true", help="absolute precision (default: relative)")
    ap.add_argument("--kernels", default="numba", choices=("auto", "numba", "numpy"),
                    help="native kernels (default numba: loaded once, as for repeated solves in one process)")
    ap.add_argument("--repeat", type=int, default=1, help="take the best of this many solves per side")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import stormpy

    stormpy.developer.set_log_level(stormpy.developer.LogLevel.ERR)
    # warm-up: compiled kernels (or their cache), Storm's first call
    warm = random_imdp(200, choices=5, successors=2, exits=0.3, seed=99)
    if _kernels.enabled():
        _kernels.compiled()  # load them now: from here on they serve every size
    for nature in ("min", "max"):
        solve(Problem.reach(warm, warm.labels["goal"], nature=nature), IVI(kernels="numba"))
    relative = not args.absolute
    storm_solve(storm_model(warm, warm.labels), 'Pmax=? [F "goal"]', "ROBUST", args.precision, relative)

    kernels = args.kernels if _kernels.enabled() else "numpy only (numba not installed or disabled)"
    kind = "relative" if relative else "absolute"
    print(f"native kernels: {kernels}; precision {args.precision:g} ({kind})\n")
    rows = []
    header = ("| states | choices | transitions | mode | Storm build s | Storm solve s | native s | native it "
              "| native/Storm | Storm rel. error | native rel. error | native certified |")
    print(header)
    print("|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        model = random_imdp(n, choices=5, successors=2, exits=0.3, seed=args.seed)
        goal = model.labels["goal"]
        t0 = time.perf_counter()
        smodel = storm_model(model, model.labels)
        build = time.perf_counter() - t0
        for mode, nature in (("ROBUST", "min"), ("COOPERATIVE", "max")):
            storm_s, native_s = np.inf, np.inf
            for _ in range(args.repeat):
                sv, s_sec = storm_solve(smodel, 'Pmax=? [F "goal"]', mode, args.precision, relative)
                sol = solve(Problem.reach(model, goal, nature=nature),
                            IVI(precision=args.precision, relative=relative, kernels=args.kernels))
                storm_s, native_s = min(storm_s, s_sec), min(native_s, sol.seconds)
            # relative errors against a reference certified within 1e-10 relative (not timed)
            ref = solve(Problem.reach(model, goal, nature=nature), IVI(precision=1e-10)).values
            storm_err, native_err = relative_error(sv, ref), relative_error(sol.values, ref)
            line = (f"| {n:,} | {model.num_choices:,} | {model.num_transitions:,} | {mode} | {build:.2f} | "
                    f"{storm_s:.3f} | {native_s:.3f} | {sol.iterations} | {native_s / storm_s:.2f} | "
                    f"{storm_err:.1e} | {native_err:.1e} | {'yes' if sol.converged else 'no'} |")
            rows.append(line)
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
