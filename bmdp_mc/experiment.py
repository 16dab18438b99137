"""The main job (``bmdp-mc run``): map -> abstraction (cached) -> phiG and phiS -> plan -> simulate ->
a table like the paper's Table 1, its JSON, and plots.

Rows come from *methods*: :func:`bmdp_rows` here; a baseline module under ``bmdp_mc.baselines`` joins
by defining ``main_job_rows(context: Context, specs: dict[str, str]) -> list[Row]`` (selected with
``--with-<name>``, :data:`bmdp_mc.baselines.BASELINES`; :class:`~bmdp_mc.methods.Context` and :class:`~bmdp_mc.methods.Row` in
:mod:`bmdp_mc.methods`), so that every method runs on the same workspace, specs, run count and seed.

The abstraction is cached as ``DIR/cache/abstraction-<key>.npz``, ``key`` hashing the workspace digest,
the build options, the abstraction file format and the version of the construction
(:data:`~bmdp_mc.abstraction.build.CONSTRUCTION` and its parameters); it is rebuilt only when one
of them changes; an unreadable entry (e.g. truncated by a full disk) is rebuilt with a one-line notice. The
abstraction time in the table is the build's wall time, stored in the file (so a cached run reports
the time of the build that made it). Before the first plan a one-line formula is translated and a
two-state model solved once, so that loading the LTL parser and the solver's compiled kernels (one-time
costs of a process, about 1 s and up to 10 s) is not counted as policy time.

Output: per spec the figures ``<spec>_route``, ``<spec>_values`` and ``<spec>_trajectories`` (PNG, or
SVG with ``figure_format="svg"``) and the policy file; ``table.md``; ``results.json`` (the rows, the
stages with their times, the command line and the versions); ``report.html`` (:mod:`bmdp_mc.report`).
The default workspace is the warehouse bundled with the package (:func:`bmdp_mc.bundled.bundled_path`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import platform
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from .abstraction.build import DEFAULT_DENSITY
from .atomic import atomic_path, write_text_atomic
from .baselines import BASELINES
from .bundled import bundled_path
from .errors import AbstractionFileError, BmdpError
from .methods import Context, Row
from .plotting import FIGURE_FORMATS, image_path
from .progress import activity
from .workspace import Workspace, load_workspace

if TYPE_CHECKING:
    from .abstraction import Abstraction

__all__ = ["SPECS", "DEFAULT_WORKSPACE", "COMPLETE", "cached_abstraction", "cache_path",
           "bmdp_rows", "method_rows", "run_main_job", "format_table", "format_summary", "format_range", "format_probability",
           "versions"]

#: The paper's tasks.
SPECS: dict[str, str] = {
    "phiG": "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9",
    "phiS": "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))",
}
#: The bundled warehouse (``models/warehouse.json`` in the repository, package data when installed).
DEFAULT_WORKSPACE: Path = bundled_path("warehouse.json")
#: Written last into the output folder, after every other file is complete (removed when a run starts).
COMPLETE = "complete"
#: Simulated paths drawn per spec.
PLOTTED_PATHS = 20
def _cache_key(ws: Workspace, options: dict[str, Any]) -> str:
    from .abstraction import FORMAT
    from .abstraction.build import CONSTRUCTION
    from .abstraction.entry import DELTA, FACTOR, FIRST, PRUNE, RATIO, WINDOW

    construction = {"version": CONSTRUCTION, "delta": DELTA, "factor": FACTOR, "first": FIRST, "ratio": RATIO,
                    "prune": PRUNE, "window": WINDOW}
    text = json.dumps(
        {"workspace": ws.digest(), "options": options, "format": FORMAT, "construction": construction},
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
    ``context.seed + i`` for the i-th spec), draw the figures."""
    from .planning import plan
    from .plotting_policy import plan_view, plot_route, plot_trajectories, plot_values
    from .simulation import simulate

    t0 = time.perf_counter()
    abstraction, cached = cached_abstraction(context.workspace, context.out / "cache", density=context.density,
                                             triangles=context.triangles, jobs=context.jobs, log=context.log)
    context.stage("abstraction", time.perf_counter() - t0,
                  f"{'from the cache' if cached else 'built'}: {abstraction.summary()}")
    t0 = time.perf_counter()
    _warm_up(abstraction)
    context.stage("warm-up", time.perf_counter() - t0, "LTL parser and solver kernels loaded (not policy time)")
    ws, tri = abstraction.workspace, abstraction.triangulation
    # the previous spec's times: the estimates behind the progress lines' ETA (a simulation's time
    # depends on the robot time of its runs far more than on their number)
    took: dict[str, float] = {}
    rows = []
    for index, (name, spec) in enumerate(specs.items()):
        t0 = time.perf_counter()
        with activity(f"{name} plan ({PLAN_REPEATS} times)", expected=took.get("plan")):
            # one plan held at a time (a big map's product and solver arrays are most of the memory budget);
            # the earlier repeats keep only their times
            timings = []
            for _ in range(PLAN_REPEATS):
                result = None  # the previous plan (or spec's) freed before the next is made
                result = plan(abstraction, spec, kernels=PLAN_KERNELS, max_memory=context.max_memory)
                timings.append(dict(result.seconds, policy=result.policy_seconds))
        took["plan"] = time.perf_counter() - t0
        policy_seconds = float(np.median([t["policy"] for t in timings]))
        with atomic_path(context.out / f"{name}_policy.npz") as tmp:
            result.save(tmp)
        r = result.pessimistic
        context.stage(f"{name} plan", policy_seconds,
                      f"median of {PLAN_REPEATS}; {result.product.num_states} product states; "
                      f"pessimistic {format_range(r['lower'], r['upper'])} at the start")
        t0 = time.perf_counter()
        # seed + index: independent samples per spec (the specs' routes may coincide)
        with activity(f"{name} simulate {context.runs} runs", expected=took.get("simulate")):
            outcome = simulate(abstraction, result, which="pessimistic", runs=context.runs, seed=context.seed + index,
                               record=PLOTTED_PATHS)
        seconds = took["simulate"] = time.perf_counter() - t0
        summary = outcome.summary()
        lo, hi = summary["ci95"]
        context.stage(f"{name} simulate", seconds,
                      f"{summary['successes']}/{summary['runs']} successes (95% [{lo:.3f}, {hi:.3f}]), "
                      + ", ".join(f"{k} {v}" for k, v in summary["failures"].items()))
        t0 = time.perf_counter()
        view = plan_view(result, name)
        recorded = min(PLOTTED_PATHS, context.runs)
        with activity(f"{name} figures", expected=took.get("figures")):
            figures = {
                "route": plot_route(ws, view, context.figure(name, "route")),
                "values": plot_values(ws, view, context.figure(name, "values")),
                "trajectories": plot_trajectories(
                    ws, tri, outcome.paths, outcome.status[:recorded] == 1, context.figure(name, "trajectories"),
                    title=f"{name}: {recorded} of the {context.runs} simulated runs of the pessimistic policy",
                    formula=spec),
            }
        took["figures"] = time.perf_counter() - t0
        context.stage(f"{name} figures", took["figures"],
                      f"route ({len(view.route)} steps, {view.route_end}), values, trajectories")
        rows.append(Row(
            method="bmdp", spec=name, abstraction_seconds=abstraction.seconds, policy_seconds=policy_seconds,
            success_rate=summary["success_rate"], lower=r["lower"], upper=r["upper"],
            extra={"formula": spec, "ci95": summary["ci95"], "failures": summary["failures"],
                   "mean_time": summary["mean_time"], "runs": summary["runs"], "cached": cached,
                   "policy_seconds_parts": {k: float(np.median([t[k] for t in timings]))
                                            for k in ("dfa", "product", "solve")},
                   "policy_seconds_runs": [t["policy"] for t in timings],
                   "optimistic": result.optimistic, "product_states": result.product.num_states,
                   "simulation_seconds": seconds, "route_steps": len(view.route), "route_end": view.route_end,
                   "figures": {k: v.name for k, v in figures.items()}, "policy_file": f"{name}_policy.npz"},
        ))
    return rows


def method_rows(name: str) -> Callable[[Context, dict[str, str]], list[Row]]:
    """The row producer of method ``name``: ``bmdp`` (:func:`bmdp_rows`) or a key of :data:`~bmdp_mc.baselines.BASELINES`
    (imported on first use: the baselines need more than the main job does)."""
    if name == "bmdp":
        return bmdp_rows
    if name not in BASELINES:
        raise BmdpError(f"method {name!r} is not available (choose bmdp, {', '.join(BASELINES)})")
    return importlib.import_module(BASELINES[name]).main_job_rows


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


def format_probability(v: float) -> str:
    """A probability for people: ``0``, ``1``, ``0.9731``, ``3.98e-41``, never rounded to 1 or 0."""
    if v in (0.0, 1.0):
        return f"{v:g}"
    if 1e-3 <= v < 1.0:
        text = f"{v:.4f}"
        digits = 6
        while float(text) in (0.0, 1.0):  # as many digits as it takes to stay below 1
            text, digits = f"{v:.{digits}g}", digits + 2
        return text
    return f"{v:.3g}"


def format_range(lower: float | None, upper: float | None) -> str:
    """``[lower, upper]`` of two probabilities (``-`` when there is none)."""
    return "-" if lower is None or upper is None else f"[{format_probability(lower)}, {format_probability(upper)}]"


def format_summary(rows: list[Row]) -> str:
    """The rows as an aligned plain-text table with units, and what its columns mean."""
    header = ("method", "task", "abstraction", "policy", "runs", "success rate", "95% interval",
              "pessimistic", "optimistic")
    body = []
    for r in rows:
        opt = r.extra.get("optimistic")
        ci = r.extra.get("ci95")
        body.append((
            r.method, r.spec,
            "-" if r.abstraction_seconds is None else f"{r.abstraction_seconds:.2f} s",
            f"{r.policy_seconds:.4f} s",
            str(r.extra.get("runs", "-")),
            f"{r.success_rate:.3f}",
            "-" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]",
            format_range(r.lower, r.upper),
            "-" if opt is None else format_range(opt["lower"], opt["upper"]),
        ))
    right = {2, 3, 4, 5}
    widths = [max(len(line[i]) for line in (header, *body)) for i in range(len(header))]

    def line(cells) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    lines = [line(header), line(["-" * w for w in widths]), *map(line, body), ""]
    lines += [
        "abstraction, policy: wall-clock time of the abstraction build (cached: the build that made it) and of",
        "  computing both policies (DFA, product, solves; median of the repeats).",
        "success rate: fraction of the simulated runs of the executed policy that satisfied the task, with its",
        "  95% Wilson interval.",
        "pessimistic, optimistic: [lower, upper], the probability of satisfying the task from the start under",
        "  that policy, nature choosing the interval probabilities against it / for it (smr: its point MDP's",
        "  value; imdp: none).",
    ]
    return "\n".join(lines)


def versions() -> dict[str, str]:
    """Versions of Python, the platform, bmdp_mc and its main dependencies (those installed)."""
    from importlib.metadata import PackageNotFoundError, version

    from . import __version__

    out = {"python": platform.python_version(), "platform": platform.platform(), "bmdp_mc": __version__}
    for name in ("numpy", "scipy", "shapely", "triangle", "lark", "stormpy", "numba", "matplotlib"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def run_main_job(workspace: str | Path = DEFAULT_WORKSPACE, *, out: str | Path = "out", runs: int = 1000,
                 seed: int = 0, density: float = DEFAULT_DENSITY, triangles: int | None = None, jobs: int | None = None,
                 methods: tuple[str, ...] = ("bmdp",), specs: dict[str, str] | None = None,
                 options: dict[str, Any] | None = None, figure_format: str = "png",
                 command: list[str] | None = None, max_memory: int | None = None,
                 log: Callable[[str], None] = lambda s: None) -> list[Row]:
    """Run the main job; writes ``table.md``, ``results.json``, the figures (``figure_format`` png or
    svg) and ``report.html`` into ``out`` (each file atomically), and last the marker file
    :data:`COMPLETE` (removed first: a folder without it holds an interrupted or failed run); ``options``
    go to the methods (:attr:`Context.options`); ``command`` is recorded as the command line that ran the
    job (None: called from Python); ``max_memory`` (bytes) refuses a plan estimated to need more."""
    from .report import write_report

    started = time.perf_counter()
    if figure_format not in FIGURE_FORMATS:
        raise BmdpError(f"figure format {figure_format!r} is not one of {', '.join(FIGURE_FORMATS)}")
    image_path(f"figure.{figure_format}")  # matplotlib is there and writes the format, before any work
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / COMPLETE).unlink(missing_ok=True)  # the folder is incomplete until the marker is rewritten
    ws = load_workspace(workspace)
    context = Context(ws, out, runs, seed, density, jobs, log, dict(options or {}), triangles, figure_format,
                      max_memory=max_memory)
    specs = dict(SPECS if specs is None else specs)
    producers = [method_rows(m) for m in methods]  # fail on an unknown method before any work
    rows = [row for producer in producers for row in producer(context, specs)]
    write_text_atomic(out / "table.md", format_table(rows) + "\n")
    write_text_atomic(out / "results.json", json.dumps(
        {"workspace": str(workspace), "workspace_name": ws.name, "runs": runs, "seed": seed, "density": density,
         "triangles": triangles, "seconds": time.perf_counter() - started, "rows": [r.to_json() for r in rows],
         "methods": list(methods), "specs": specs, "figure_format": figure_format,
         "stages": [asdict(s) for s in context.stages],
         "command": None if command is None else list(command), "versions": versions(),
         "finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}, indent=1))
    write_report(out)
    write_text_atomic(out / COMPLETE, json.dumps({"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                  "files": sorted(p.name for p in out.iterdir() if p.is_file())}) + "\n")
    return rows
