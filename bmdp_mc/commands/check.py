"""``bmdp-mc check MODEL PROP [--engine native|storm|both] [--const N=V,...] [--json]``: solve queries on a model file.

``PROP`` is one query or the path of a PRISM properties file (every query in it is checked, one row each;
``--json`` then prints a list). Native values are certified within ``--precision`` (default 1e-6,
relative to the value; ``--absolute`` for an absolute bound). Exit status 0, or 1 when ``--engine both``
finds native and Storm values further apart than ``max(1e-6, 2 * precision)`` relative to the value
(absolute with ``--absolute``) for some query. A properties file that does not parse is refused (exit 2,
naming its line and column); a query in it that parses but cannot be checked (e.g. LTL that is not
co-safe) is reported on stderr with its line, as PRISM does, the other queries are checked, and the
exit status is 2.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

from ..checking import AGREEMENT, ENGINES, Failure, Result, check, check_file
from ..errors import PropertyError, message_lines
from .argtypes import positive_float

__all__ = ["register", "run", "parse_constants"]

_INT = re.compile(r"[+-]?\d+")
_FLOAT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def register(subparsers) -> None:
    """Add the ``check`` sub-command."""
    parser = subparsers.add_parser(
        "check",
        help="model-check Pmax/Pmin/R queries (or a PRISM properties file) on an interval MDP file",
        description="Model-check a PRISM-syntax query such as 'Pmax=? [F \"goal\"]' (reachability, until, "
        "step-bounded, co-safe LTL over quoted labels, PRISM's Pmaxmin/Pmaxmax/Pminmax/Pminmin, expected "
        "rewards R{\"r\"}max=? [F phi] and R=? [C<=k]), or every query of a PRISM properties file, on a model "
        "file (.prism/.nm/.pm, .drn, .umb, .tra, .bmdp). Reports the value with nature minimising (lower) and "
        "maximising (upper) the probability or reward.",
    )
    parser.add_argument("model", metavar="MODEL", help="model file")
    parser.add_argument(
        "prop", metavar="PROP",
        help="query, e.g. 'Pmax=? [F \"goal\"]' or 'Pmin=? [\"a\" U<=20 s=3]', or a properties file (.props)",
    )
    parser.add_argument("--engine", choices=ENGINES, default="native", help="solver (default native); both cross-checks with Storm")
    parser.add_argument("--const", metavar="N=V,...", default="", help="constant values in PRISM's syntax, e.g. delta=0.05,K=2")
    parser.add_argument("--precision", metavar="E", type=positive_float, default=None,
                        help="certified precision of the native values (default 1e-6), relative unless --absolute")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--relative", dest="relative", action="store_const", const=True, default=None,
                      help="the precision is relative to each value (default), as Storm's and PRISM's")
    mode.add_argument("--absolute", dest="relative", action="store_const", const=False,
                      help="the precision is an absolute bound on each value's error")
    parser.add_argument("--json", action="store_true", help="print JSON (one object; a list for a properties file)")
    parser.set_defaults(run=run)


def parse_constants(text: str) -> dict[str, object]:
    """``"delta=0.05,K=2,b=true"`` -> ``{"delta": 0.05, "K": 2, "b": True}`` (PRISM's ``-const`` syntax)."""
    out: dict[str, object] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, eq, value = (x.strip() for x in item.partition("="))
        if not eq or not _NAME.fullmatch(name) or not value:
            raise PropertyError(f"bad constant definition {item!r}: expected NAME=VALUE, e.g. delta=0.05")
        if value in ("true", "false"):
            out[name] = value == "true"
        elif _INT.fullmatch(value):
            out[name] = int(value)
        elif _FLOAT.fullmatch(value):
            out[name] = float(value)
        else:
            raise PropertyError(f"bad value {value!r} of constant {name!r}: expected a number, true or false")
    return out


def _is_file(text: str) -> bool:
    """Whether ``text`` names an existing file (False for a query too long to be a file name)."""
    try:
        return Path(text).is_file()
    except (OSError, ValueError):
        return False


def run(args: argparse.Namespace) -> int:
    """Run ``check``; 2 when a query of a properties file could not be checked (the others are), else 1
    when a Storm cross-check disagrees, else 0."""
    constants = parse_constants(args.const)
    if _is_file(args.prop):
        rows = check_file(args.model, args.prop, engine=args.engine, constants=constants,
                          precision=args.precision, relative=args.relative, keep_going=True)
        if args.json:
            print(json.dumps([{"model": str(args.model), **_json(r)} for r in rows]))
        else:
            print(_table(str(args.model), rows))
        failures = [r for r in rows if isinstance(r, Failure)]
        for failure in failures:
            print(f"bmdp-mc check: error: {message_lines(failure.message)}", file=sys.stderr)
        results = [r for r in rows if isinstance(r, Result)]
        if failures:
            return 2
    else:
        results = [check(args.model, args.prop, engine=args.engine, constants=constants,
                         precision=args.precision, relative=args.relative)]
        if args.json:
            print(json.dumps({"model": str(args.model), **_json(results[0])}))
        else:
            print(_text(str(args.model), results[0]))
    return 1 if any(r.agrees is False for r in results) else 0


def _json(result: Result | Failure) -> dict:
    """``to_json`` with infinite values (expected rewards where the target is missed) as the string ``"inf"``:
    strict JSON has no infinity."""
    return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in result.to_json().items()}


def _table(model: str, results: list[Result | Failure]) -> str:
    rows = [("name", "property", "lower", "upper", "value", "error", "storm")]
    base = None
    for r in results:
        if isinstance(r, Failure):
            rows.append((r.property.name or "", r.property.text, "-", "-", f"not checked (line {r.line})", "-", ""))
            continue
        if base is None:
            base = r.model if r.product is None else r.product.model
        storm = "" if r.comparison is None else (
            f"{r.comparison}: {'agree' if r.agrees else 'DISAGREE'} ({_difference(r)})"
        )
        value = "" if r.value is None else f"{r.value:.10g}"
        if r.satisfied is not None:
            value = f"{value} ({str(r.satisfied).lower()})"
        error = "" if r.error_bound is None else f"{r.error_bound:.1e}"
        rows.append((r.name or "", r.property.text, f"{r.lower:.10g}", f"{r.upper:.10g}", value, error, storm))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [f"model      {model}" + ("" if base is None else
                                          f": {base.num_states} states, {base.num_choices} choices, {base.num_transitions} transitions")]
    lines += ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    if any(isinstance(r, Result) and r.converged is False for r in results):
        lines.append("warning    the solver stopped before certifying the precision for some query (see error)")
    return "\n".join(lines)


def _difference(result: Result) -> str:
    """The cross-check's largest difference and the tolerance it was held to."""
    tolerance = result.agreement if result.agreement is not None else AGREEMENT
    if result.relative:
        return f"max |native - storm| / value {result.max_rel_diff:.2e} (tolerance {tolerance:g} relative)"
    return f"max |native - storm| {result.max_abs_diff:.2e} (tolerance {tolerance:g} absolute)"


def _text(model: str, result: Result) -> str:
    seconds = ", ".join(f"{name} {value:.3f} s" for name, value in result.seconds.items())
    base = result.model if result.product is None else result.product.model
    what = "reward" if result.property.quantity == "R" else "probability"
    lines = [
        f"model      {model}: {base.num_states} states, {base.num_choices} choices, {base.num_transitions} transitions",
        f"property   {result.property.text}",
        f"lower      {result.lower:.10g}   (nature minimises the {what})",
        f"upper      {result.upper:.10g}   (nature maximises the {what})",
    ]
    if result.value is not None:
        lines.append(f"value      {result.value:.10g}   (the query's resolution)")
    if result.satisfied is not None:
        relation, p = result.property.bound
        sure = "" if result.certain else "; within the error bound of the threshold: not certain"
        lines.append(f"satisfied  {str(result.satisfied).lower()}   (value {relation} {p:g} at the initial state; "
                     f"{int(result.satisfying.sum())} of {len(result.satisfying)} states satisfy it{sure})")
    mode = "relative" if result.relative else "absolute"
    if result.error_bound is not None:
        lines.append(f"error      <= {result.error_bound:.2e}   (certified; precision {result.precision:g} {mode})")
    else:
        lines.append("error      not certified (Storm's value iteration, or expected rewards)")
    if result.product is not None:
        lines.insert(2, (
            f"product    {result.states} states, {result.choices} choices, {result.transitions} transitions "
            f"(model x DFA of {result.product.dfa.num_states} states; values and policies are over these)"
        ))
    if result.converged is False:
        lines.append("warning    the solver stopped before certifying the precision (max iterations)")
    if result.comparison is not None:
        verdict = "agree" if result.agrees else "DISAGREE"
        lines.append(
            f"storm      {result.comparison}: lower {result.storm_lower:.10g}, upper {result.storm_upper:.10g}, "
            f"{_difference(result)}: {verdict}"
        )
    lines.append(f"time       {seconds}")
    return "\n".join(lines)
