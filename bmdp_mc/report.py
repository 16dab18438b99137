"""The main job's report: ``OUT/report.html``, one page that opens in a browser without a network
(inline style, no scripts, images referenced by file name in the same folder): the results table, per
task its figures, the stages with their times, the command line and the versions.

:func:`write_report` builds it from ``OUT/results.json`` and the figures beside it, so that
``bmdp-mc report OUT`` rewrites it for an existing output folder.
"""

from __future__ import annotations

import html
import json
import os
import shlex
from pathlib import Path
from typing import Any

from .errors import BmdpError

__all__ = ["write_report", "render_report", "ReportError", "REPORT_NAME", "FIGURE_CAPTIONS"]

REPORT_NAME = "report.html"

#: Figure key -> caption (the figures of :data:`bmdp_mc.experiment.FIGURES`).
FIGURE_CAPTIONS: dict[str, str] = {
    "route": "The route the pessimistic policy aims at from the start: one arrow per triangle, one colour per "
             "stage of the task (DFA state), the triangles of each stage shaded.",
    "values": "Per triangle, the probability of satisfying the task when starting there: guaranteed by the "
              "pessimistic policy (its lower bound) and at best (the optimistic policy's upper bound), on one "
              "linear scale from 0 to 1.",
    "trajectories": "Simulated runs of the continuous robot under the pessimistic policy (green: the task was "
                    "satisfied; red: failed, x at the end).",
}

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
td { white-space: nowrap; } td.wrap { white-space: normal; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
code, pre { font-family: ui-monospace, monospace; font-size: 0.9em; }
pre { background: #f5f5f5; padding: 0.6em; overflow-x: auto; white-space: pre-wrap; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figure img.map { width: 760px; }
figcaption { font-size: 0.9em; color: #444; }
p.note { font-size: 0.9em; color: #444; }
"""


class ReportError(BmdpError):
    """An output folder without a readable ``results.json``."""


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _results_table(rows: list[dict[str, Any]]) -> str:
    from .experiment import format_range

    head = ("method", "task", "abstraction time (s)", "policy time (s)", "runs", "success rate", "95% interval",
            "pessimistic [lower, upper]", "optimistic [lower, upper]")
    out = ["<table>", "<tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        opt = r.get("optimistic")
        ci = r.get("ci95")
        cells = [
            (r["method"], ""), (r["spec"], ""),
            ("-" if r.get("abstraction_seconds") is None else f"{r['abstraction_seconds']:.2f}", "num"),
            (f"{r['policy_seconds']:.4f}", "num"),
            (r.get("runs", "-"), "num"),
            (f"{r['success_rate']:.3f}", "num"),
            ("-" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]", ""),
            (format_range(r.get("lower"), r.get("upper")), ""),
            ("-" if opt is None else format_range(opt["lower"], opt["upper"]), ""),
        ]
        out.append("<tr>" + "".join(f'<td class="{c}">{_e(v)}</td>' if c else f"<td>{_e(v)}</td>"
                                    for v, c in cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _figures(out: Path, rows: list[dict[str, Any]], specs: dict[str, str]) -> str:
    parts = []
    for name, formula in specs.items():
        figures = {}
        for r in rows:
            if r["spec"] == name and isinstance(r.get("figures"), dict):
                figures.update(r["figures"])
        parts.append(f"<h2>{_e(name)}</h2>\n<p>Task: <code>{_e(formula)}</code></p>")
        for key, caption in FIGURE_CAPTIONS.items():
            file = figures.get(key)
            if file is None:
                continue
            if not (out / file).is_file():
                raise ReportError(f"{out / file}: figure listed in results.json is missing")
            wide = ' class="map"' if key != "values" else ""
            parts.append(f'<figure><img{wide} src="{_e(file)}" alt="{_e(name)}: {_e(key)}">'
                         f"<figcaption>{_e(caption)}</figcaption></figure>")
    return "\n".join(parts)


def render_report(out: str | Path, results: dict[str, Any]) -> str:
    """The report page (HTML text) of the output folder ``out`` with the contents of its results.json."""
    out = Path(out)
    rows = results.get("rows", [])
    specs = results.get("specs") or {r["spec"]: r.get("formula", "") for r in rows}
    command = results.get("command")
    command_text = "called from Python (bmdp_mc.experiment.run_main_job)" if command is None else \
        shlex.join(str(a) for a in command)
    title = f"bmdp-mc run: {results.get('workspace_name', Path(str(results.get('workspace', ''))).stem)}"
    stages = results.get("stages", [])
    stage_rows = "\n".join(f'<tr><td>{_e(s["name"])}</td><td class="num">{s["seconds"]:.3f}</td>'
                           f'<td class="wrap">{_e(s.get("detail", ""))}</td></tr>' for s in stages)
    version_rows = "\n".join(f"<tr><td>{_e(k)}</td><td>{_e(v)}</td></tr>"
                             for k, v in results.get("versions", {}).items())
    triangles = results.get("triangles")
    settings = (f"{results.get('runs')} runs per task, seed {results.get('seed')}, density {results.get('density', 0):g}, "
                f"{'the map’s triangle count' if triangles is None else f'{triangles} triangles'}")
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{_e(title)}</title>
<style>{_STYLE}</style>
</head>
<body>
<h1>{_e(title)}</h1>
<p>For each task below, bmdp-mc planned on a bounded-parameter MDP abstraction of the map
the pessimistic policy, which maximises the probability of the task however the interval
probabilities are resolved, and simulated the continuous robot executing it from the start (the star).</p>
<p>Workspace <code>{_e(results.get('workspace', ''))}</code>; {_e(settings)}; finished {_e(results.get('finished', '?'))},
{_e(f"{results.get('seconds', 0.0):.1f}")} s in all.</p>
<h2>Results</h2>
{_results_table(rows)}
<p class="note">Times are wall clock (a cached abstraction reports the time of the build that made it; the policy
time is DFA, product and both solves). Success rate: the fraction of simulated runs of the executed policy that
satisfied the task, with its 95% Wilson interval. [lower, upper]: the probability of satisfying the task from the
start under that fixed policy, nature choosing the interval probabilities against it / for it (smr: its point
MDP's value; imdp: none).</p>
{_figures(out, rows, specs)}
<h2>Stages</h2>
<table>
<tr><th>stage</th><th>seconds</th><th>detail</th></tr>
{stage_rows}
</table>
<h2>Command line</h2>
<pre>{_e(command_text)}</pre>
<h2>Versions</h2>
<table>
{version_rows}
</table>
</body>
</html>
"""


def write_report(out: str | Path) -> Path:
    """Write ``out/report.html`` from ``out/results.json`` and the figures beside it (atomically) and
    return its path."""
    out = Path(out)
    source = out / "results.json"
    try:
        results = json.loads(source.read_text())
    except FileNotFoundError:
        raise ReportError(f"{source}: no such file (is {out} an output folder of `bmdp-mc run`?)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{source}: not readable results ({exc})") from None
    if not isinstance(results, dict) or not isinstance(results.get("rows"), list):
        raise ReportError(f"{source}: not the results of `bmdp-mc run` (no rows)")
    try:
        text = render_report(out, results)
    except (KeyError, TypeError, ValueError) as exc:
        raise ReportError(f"{source}: incomplete results ({exc!r})") from None
    path = out / REPORT_NAME
    tmp = path.with_name(f".{REPORT_NAME}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path
