"""The main job (``bmdp-mc run``): map -> abstraction (cached) -> phiG and phiS -> plan -> simulate ->
a table like the paper's Table 1, its JSON, and plots.

Rows come from *methods*: :func:`bmdp_rows` here; a baseline module ``bmdp_mc.baselines.<name>`` joins
by defining ``main_job_rows(context: Context, specs: dict[str, str]) -> list[Row]`` (selected with
``--with-<name>``), so that every method runs on the same workspace, specs, run count and seed.

The abstraction is cached as ``DIR/cache/abstraction-<key>.npz``, ``key`` hashing the workspace digest,
the build options, the abstraction file format and the version of the construction
(:data:`~bmdp_mc.abstraction.build.CONSTRUCTION`, with the default margin); it is rebuilt only when one
of them changes; an unreadable entry (e.g. truncated by a full disk) is rebuilt with a one-line notice. The
abstraction time in the table is the build's wall time, stored in the file (so a cached run reports
the time of the build that made it). Before the first plan a one-line formula is translated and a
two-state model solved once, so that loading the LTL parser and the solver's compiled kernels (one-time
costs of a process, about 1 s and up to 10 s) is not counted as policy time.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .atomic import atomic_path, write_text_atomic
from .errors import AbstractionFileError, BmdpError
from .workspace import Workspace, load_workspace

if TYPE_CHECKING:
    from .abstraction import Abstraction

__all__ = ["SPECS", "DEFAULT_WORKSPACE", "COMPLETE", "Row", "Context", "cached_abstraction", "cache_path", "bmdp_rows", "run_main_job",
           "format_table"]

#: The paper's tasks.
SPECS: dict[str, str] = {
    "phiG": "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9",
    "phiS": "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))",
}
DEFAULT_WORKSPACE = "models/warehouse.json"
#: Written last into the output folder, after every other file is complete (removed when a run starts).
COMPLETE = "complete"
#: Simulated paths drawn per spec.
PLOTTED_PATHS = 20


@dataclass
class Row:
    """One line of the table: a method on a spec. ``extra`` holds method-specific JSON fields."""

    method: str
    spec: str
    abstraction_seconds: float | None
    policy_seconds: float
    success_rate: float
    lower: float | None
    upper: float | None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The row as a flat JSON object."""
        d = asdict(self)
        return {**{k: v for k, v in d.items() if k != "extra"}, **d["extra"]}


@dataclass
class Context:
    """What every method gets: the workspace, the output directory and the run options."""

    workspace: Workspace
    out: Path
    runs: int
    seed: int
    density: float
    jobs: int | None
    log: Callable[[str], None]
    #: Method-specific options from the command line, e.g. ``imdp_seconds``.
    options: dict[str, Any] = field(default_factory=dict)
    #: Target triangle count of the abstraction (None: the map's).
    triangles: int | None = None


def _cache_key(ws: Workspace, options: dict[str, Any]) -> str:
    from .abstraction import FORMAT
    from .abstraction.boundary import MARGIN
    from .abstraction.build import CONSTRUCTION

    text = json.dumps(
        {"workspace": ws.digest(), "options": options, "format": FORMAT, "construction": CONSTRUCTION, "margin": MARGIN},
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cached_abstraction(ws: Workspace, cache: Path, *, density: float, triangles: int | None = None,
                       jobs: int | None = None, log: Callable[[str], None] = lambda s: None) -> tuple[Any, bool]:
    """The abstraction of ``ws`` at ``density`` (and ``triangles``, default the map's) from ``cache``
    (built and stored there when missing); returns (abstraction, True when it came from the cache)."""
    from .abstraction import build, load

    path = cache_path(ws, cache, density=density, triangles=triangles)
    if path.exists():
        try:
            abstraction = load(path)
        except AbstractionFileError as exc:  # e.g. truncated by a full disk: rebuild it
            log(f"abstraction: rebuilding the unreadable cache entry ({exc})")
        else:
            log(f"abstraction: cached {path}")
            return abstraction, True
    log(f"abstraction: building {ws.name} at density {density:g} (cache {path})")
    abstraction = build(ws, density=density, triangles=triangles, jobs=jobs, progress=sys.stderr.isatty())
    cache.mkdir(parents=True, exist_ok=True)
    abstraction.save(path)  # atomic: an interrupted save leaves no entry
    return abstraction, False


def cache_path(ws: Workspace, cache: Path, *, density: float, triangles: int | None = None) -> Path:
    """The cache entry of the abstraction of ``ws`` at ``density`` and ``triangles`` under ``cache``."""
    key = _cache_key(ws, {"density": float(density), "triangles": triangles})
    return cache / f"abstraction-{key}.npz"


#: Solver kernels of the main job's plans: the compiled ones (when numba is installed), loaded once by
#: :func:`_warm_up`; a one-shot ``bmdp-mc plan`` keeps the size rule, which avoids that loading time.
PLAN_KERNELS = "numba"

#: Each spec is planned this many times (the same computation from scratch); the table reports the median
#: policy time (the paper reports averages over 50 runs).
PLAN_REPEATS = 3


def _warm_up(abstraction: Abstraction) -> None:
    """One-time loading outside the timed policy computation: the LTL parser and the solver's compiled
    kernels when numba is installed (compiled or loaded from numba's cache on first use), by planning
    ``F <first region>`` on the abstraction; the main job then plans with those kernels whatever the
    product's size (:data:`PLAN_KERNELS`)."""
    from .planning import plan

    regions = abstraction.triangulation.region_names
    if regions:
        plan(abstraction, f"F {regions[0]}", kernels=PLAN_KERNELS)


def bmdp_rows(context: Context, specs: dict[str, str]) -> list[Row]:
    """The BMDP method: abstraction (cached), then per spec plan, simulate the pessimistic policy (seed
    ``context.seed + i`` for the i-th spec), plot."""
    from .planning import plan
    from .plotting_policy import plot_policy_arrows, plot_trajectories, plot_value_map
    from .simulation import simulate

    abstraction, cached = cached_abstraction(context.workspace, context.out / "cache", density=context.density,
                                             triangles=context.triangles, jobs=context.jobs, log=context.log)
    context.log(f"abstraction: {abstraction.summary()}")
    _warm_up(abstraction)
    rows = []
    for index, (name, spec) in enumerate(specs.items()):
        plans = [plan(abstraction, spec, kernels=PLAN_KERNELS) for _ in range(PLAN_REPEATS)]
        result = plans[-1]
        policy_seconds = float(np.median([p.policy_seconds for p in plans]))
        with atomic_path(context.out / f"{name}_policy.npz") as tmp:
            result.save(tmp)
        context.log(f"{name}: planned in {policy_seconds:.4f} s (median of {PLAN_REPEATS}); "
                    f"pessimistic {result.pessimistic}")
        # seed + index: independent samples per spec (the specs' routes may coincide)
        outcome = simulate(abstraction, result, which="pessimistic", runs=context.runs, seed=context.seed + index,
                           record=PLOTTED_PATHS)
        summary = outcome.summary()
        context.log(f"{name}: success {summary['successes']}/{summary['runs']}, failures {summary['failures']}")
        plot_policy_arrows(abstraction, result.hybrid, context.out / f"{name}_policy.png")
        plot_value_map(abstraction, result.hybrid, context.out / f"{name}_lower.png")
        plot_trajectories(abstraction, outcome.paths, outcome.status[:PLOTTED_PATHS] == 1,
                          context.out / f"{name}_trajectories.png",
                          title=f"{PLOTTED_PATHS} runs of the pessimistic policy for {name}")
        rows.append(Row(
            method="bmdp", spec=name, abstraction_seconds=abstraction.seconds, policy_seconds=policy_seconds,
            success_rate=summary["success_rate"], lower=result.pessimistic["lower"], upper=result.pessimistic["upper"],
            extra={"formula": spec, "ci95": summary["ci95"], "failures": summary["failures"],
                   "mean_time": summary["mean_time"], "runs": summary["runs"], "cached": cached,
                   "policy_seconds_parts": {k: float(np.median([p.seconds[k] for p in plans]))
                                            for k in ("dfa", "product", "solve")},
                   "policy_seconds_runs": [p.policy_seconds for p in plans],
                   "optimistic": result.optimistic, "product_states": result.product.num_states},
        ))
    return rows


def _method(name: str) -> Callable[[Context, dict[str, str]], list[Row]]:
    if name == "bmdp":
        return bmdp_rows
    try:
        module = importlib.import_module(f"bmdp_mc.baselines.{name}")
    except ModuleNotFoundError:
        raise BmdpError(f"method {name!r} is not available (no module bmdp_mc.baselines.{name})") from None
    if not hasattr(module, "main_job_rows"):
        raise BmdpError(f"bmdp_mc.baselines.{name} has no main_job_rows(context, specs)")
    return module.main_job_rows


def format_table(rows: list[Row]) -> str:
    """The rows as a markdown table like the paper's Table 1."""
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = ["| method | spec | abstraction time (s) | policy time (s) | success rate | [lower, upper] at start |",
             "|---|---|---:|---:|---:|---|"]
    for r in rows:
        bounds = "-" if r.lower is None else f"[{r.lower:.3g}, {r.upper:.6g}]"
        lines.append(f"| {r.method} | {r.spec} | {num(r.abstraction_seconds, '.2f')} | {r.policy_seconds:.4f} | "
                     f"{r.success_rate:.3f} | {bounds} |")
    return "\n".join(lines)


def run_main_job(workspace: str | Path = DEFAULT_WORKSPACE, *, out: str | Path = "out", runs: int = 1000,
                 seed: int = 0, density: float = 750.0, triangles: int | None = None, jobs: int | None = None,
                 methods: tuple[str, ...] = ("bmdp",), specs: dict[str, str] | None = None,
                 options: dict[str, Any] | None = None,
                 log: Callable[[str], None] = lambda s: None) -> list[Row]:
    """Run the main job; writes ``table.md``, ``results.json`` and the plots into ``out`` (each file
    atomically), and last the marker file :data:`COMPLETE` (removed first: a folder without it holds an
    interrupted or failed run); ``options`` go to the methods (:attr:`Context.options`)."""
    started = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / COMPLETE).unlink(missing_ok=True)  # the folder is incomplete until the marker is rewritten
    ws = load_workspace(workspace)
    context = Context(ws, out, runs, seed, density, jobs, log, dict(options or {}), triangles)
    specs = dict(SPECS if specs is None else specs)
    producers = [_method(m) for m in methods]  # fail on an unknown method before any work
    rows = [row for producer in producers for row in producer(context, specs)]
    write_text_atomic(out / "table.md", format_table(rows) + "\n")
    write_text_atomic(out / "results.json", json.dumps(
        {"workspace": str(workspace), "runs": runs, "seed": seed, "density": density, "triangles": triangles,
         "seconds": time.perf_counter() - started, "rows": [r.to_json() for r in rows]}, indent=1))
    write_text_atomic(out / COMPLETE, json.dumps({"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                  "files": sorted(p.name for p in out.iterdir() if p.is_file())}) + "\n")
    return rows
