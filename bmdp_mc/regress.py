"""Regression manifests: suites of models and properties whose values must not drift.

A manifest is a TOML file (see README, "Regression suites")::

    [defaults]                      # optional; applies to every case that does not set the key
    tolerance = 1e-6                # absolute, default 1e-6 (0 when only rtol is set)
    rtol = 1e-5                     # relative, default 0; a value passes when either tolerance holds
    engines = ["native", "storm"]   # default: both, i.e. cross-checked
    constants = { K = 2 }           # PRISM constants, merged with a case's own (used where a case's
                                    # model or property has them)

    [[case]]
    name = "robot-grid"             # unique
    model = "../examples/robot_grid.prism"   # any format `check` loads, relative to the manifest
    property = 'Pmax=? [F "goal"]'
    lower = 0.7777777777777778      # optional expected values
    upper = 0.9444444444444444

    [[case]]
    name = "warehouse-phiS"
    workspace = "../warehouse.json" # or: abstraction = "file.npz"
    density = 100                   # build options, only with `workspace`
    spec = "F(p1 & X F p9)"         # co-safe LTL over region names; the case checks Pmax of it

A case *fails* when a value lies outside its expected value +- tolerance (``drift``: more than
``max(tolerance, rtol * |expected|)`` away), when native
and Storm disagree by the rule of ``check --engine both`` (``disagree``), or when checking raises an
error (``error``). A malformed manifest raises :class:`ManifestError` naming the case and the field.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time
import tomllib
import xml.etree.ElementTree as ET
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Iterable, Mapping

from .errors import BmdpError
from .parallel import ignore_sigint, sigint_blocked, stop_pool
from .textfile import read_text

__all__ = [
    "ManifestError",
    "Case",
    "Manifest",
    "CaseResult",
    "Run",
    "accept_updates",
    "quote_atoms",
    "load_manifest",
    "parse_manifest",
    "run_manifest",
    "run_case",
    "case_constants",
    "format_table",
    "junit_xml",
    "updated_text",
    "update_values",
    "results_json",
    "ENGINES",
    "DEFAULT_TOLERANCE",
    "PRECISION",
    "judge",
    "within",
    "CASE_KEYS",
]

#: Engine names a case may list.
ENGINES: tuple[str, ...] = ("native", "storm")
#: Absolute tolerance of expected values when the manifest sets none.
DEFAULT_TOLERANCE = 1e-6
#: Certified relative precision of the native values of a case: a thousand times inside the default
#: tolerance, so that values and ``--update`` keep their digits, and still within what double precision
#: certifies on slowly mixing abstractions (rounding, added up over the expected time in the transient
#: states, about 1e-10 relative on the corridor abstraction: at 1e-10, interval iteration runs for tens of
#: seconds into its iteration limit there).
PRECISION = 1e-9
#: Keys a ``[[case]]`` table may have.
CASE_KEYS: tuple[str, ...] = (
    "name", "model", "property", "abstraction", "workspace", "density", "triangles", "directions", "spec",
    "lower", "upper", "tolerance", "rtol", "engines", "constants",
)
_DEFAULT_KEYS = ("tolerance", "rtol", "engines", "constants")
_CONSTANT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TOP_KEYS = ("defaults", "case")
_BUILD_KEYS = ("density", "triangles", "directions")

#: Case statuses; every status but ``pass`` and ``updated`` is a failure.
PASS, UPDATED, DRIFT, DISAGREE, ERROR = "pass", "updated", "drift", "disagree", "error"


class ManifestError(BmdpError, ValueError):
    """A regression manifest is malformed; the message names the file, the case and the field."""


# ---------------------------------------------------------------------------------------------- manifest
@dataclass(frozen=True)
class Case:
    """One case of a manifest, validated; paths are absolute.

    Exactly one of ``model`` (with ``prop``, the manifest's ``property``), ``abstraction`` or ``workspace`` (with ``spec``) is set.
    ``constants`` are the case's own ``constants`` merged over those of ``[defaults]``; the names in
    ``default_constants`` came from ``[defaults]`` only and are passed only where the model or the
    property has them.
    """

    name: str
    model: Path | None = None
    prop: str | None = None
    abstraction: Path | None = None
    workspace: Path | None = None
    build: tuple[tuple[str, float | int], ...] = ()
    spec: str | None = None
    lower: float | None = None
    upper: float | None = None
    tolerance: float = DEFAULT_TOLERANCE
    engines: tuple[str, ...] = ENGINES
    rtol: float = 0.0
    constants: tuple[tuple[str, bool | int | float], ...] = ()
    default_constants: frozenset[str] = frozenset()

    @property
    def engine(self) -> str:
        """The ``engine`` argument of :func:`bmdp_mc.check` for this case."""
        return "both" if len(self.engines) == 2 else self.engines[0]

    @property
    def checked_property(self) -> str:
        """The property checked: ``property`` itself, or ``Pmax=? [spec]`` with quoted region labels."""
        if self.prop is not None:
            return self.prop
        return f"Pmax=? [{quote_atoms(self.spec or '')}]"

    @property
    def source(self) -> str:
        """The model, abstraction or workspace file, for messages."""
        return str(self.model or self.abstraction or self.workspace)


@dataclass(frozen=True)
class Manifest:
    """A parsed manifest: its file, its text (for ``--update``) and its cases in order."""

    path: Path
    text: str
    cases: tuple[Case, ...]
    raw: dict = field(repr=False, compare=False, default_factory=dict)

    @property
    def name(self) -> str:
        """The manifest's file stem (the JUnit test-suite name)."""
        return self.path.stem


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a manifest file; raises :class:`ManifestError`."""
    path = Path(path)
    if not path.exists():
        raise ManifestError(f"{path}: manifest not found")
    text = read_text(path, error=ManifestError, kind="a TOML manifest")
    return parse_manifest(text, path)


def parse_manifest(text: str, path: str | Path) -> Manifest:
    """Validate manifest ``text``; relative file names are resolved against ``path``'s directory."""
    path = Path(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ManifestError(f"{path}: invalid TOML: nested too deeply") from None
    where = str(path)
    _no_unknown(raw, _TOP_KEYS, where, "top-level key")
    defaults = raw.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ManifestError(f"{where}: 'defaults' must be a table")
    _no_unknown(defaults, _DEFAULT_KEYS, f"{where}: [defaults]", "key")
    here = f"{where}: [defaults]"
    default = {
        "tolerance": _tolerance(defaults["tolerance"], here) if "tolerance" in defaults else None,
        "rtol": _tolerance(defaults["rtol"], here, "rtol") if "rtol" in defaults else None,
        "engines": _engines(defaults.get("engines", list(ENGINES)), here),
        "constants": _constants(defaults.get("constants", {}), here),
    }
    tables = raw.get("case")
    if not isinstance(tables, list) or not tables:
        raise ManifestError(f"{where}: no cases; add at least one [[case]] table")
    cases, seen = [], set()
    for i, table in enumerate(tables):
        label = f"{where}: case #{i + 1}"
        if not isinstance(table, dict):
            raise ManifestError(f"{label}: must be a table")
        name = table.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ManifestError(f"{label}: field 'name': required, a non-empty string")
        label = f"{where}: case {name!r}"
        if name in seen:
            raise ManifestError(f"{label}: field 'name': duplicate case name")
        seen.add(name)
        cases.append(_case(table, path.parent, label, default))
    return Manifest(path=path, text=text, cases=tuple(cases), raw=raw)


def _no_unknown(table: Mapping, allowed: Iterable[str], where: str, what: str) -> None:
    allowed = tuple(allowed)
    for key in table:
        if key not in allowed:
            raise ManifestError(f"{where}: unknown {what} {key!r}; allowed: {', '.join(allowed)}")


def _case(table: dict, base: Path, label: str, default: dict[str, Any]) -> Case:
    _no_unknown(table, CASE_KEYS, label, "field")
    sources = [k for k in ("model", "abstraction", "workspace") if k in table]
    if len(sources) != 1:
        got = " and ".join(repr(k) for k in sources) if sources else "none"
        raise ManifestError(f"{label}: needs exactly one of fields 'model', 'abstraction', 'workspace' (got {got})")
    source = sources[0]
    file = _file(table[source], base, f"{label}: field {source!r}")
    needs, forbids = ("property", "spec") if source == "model" else ("spec", "property")
    if needs not in table:
        raise ManifestError(f"{label}: field {needs!r}: required with {source!r}")
    if forbids in table:
        raise ManifestError(f"{label}: field {forbids!r}: not allowed with {source!r} (use {needs!r})")
    text = table[needs]
    if not isinstance(text, str) or not text.strip():
        raise ManifestError(f"{label}: field {needs!r}: must be a non-empty string")
    build = []
    for key in _BUILD_KEYS:
        if key in table:
            if source != "workspace":
                raise ManifestError(f"{label}: field {key!r}: only allowed with 'workspace'")
            build.append((key, _positive(table[key], f"{label}: field {key!r}", integer=key != "density")))
    if "constants" in table and source != "model":
        raise ManifestError(f"{label}: field 'constants': only allowed with 'model' (PRISM-language constants)")
    own = _constants(table.get("constants", {}), label)
    tol = _tolerance(table["tolerance"], label) if "tolerance" in table else default["tolerance"]
    rtol = _tolerance(table["rtol"], label, "rtol") if "rtol" in table else default["rtol"]
    rtol = 0.0 if rtol is None else rtol
    if tol is None:  # a relative tolerance alone is not widened by the absolute default
        tol = 0.0 if rtol > 0 else DEFAULT_TOLERANCE
    lower = _expected(table, "lower", label)
    upper = _expected(table, "upper", label)
    if lower is not None and upper is not None and lower > upper and not within(lower, upper, tol, rtol):
        raise ManifestError(f"{label}: field 'lower': expected lower {lower!r} > expected upper {upper!r} "
                            f"by more than the tolerance")
    return Case(
        name=table["name"],
        model=file if source == "model" else None,
        abstraction=file if source == "abstraction" else None,
        workspace=file if source == "workspace" else None,
        prop=text if source == "model" else None,
        spec=text if source != "model" else None,
        build=tuple(build),
        lower=lower,
        upper=upper,
        tolerance=tol,
        rtol=rtol,
        engines=_engines(table["engines"], label) if "engines" in table else default["engines"],
        constants=tuple({**dict(default["constants"]), **dict(own)}.items()),
        default_constants=frozenset(dict(default["constants"])) - frozenset(dict(own)),
    )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _file(value: Any, base: Path, where: str) -> Path:
    if not isinstance(value, str) or not value:
        raise ManifestError(f"{where}: must be a file name (a string)")
    path = (base / value).resolve()
    if not path.is_file():
        raise ManifestError(f"{where}: file not found: {value} (looked for {path})")
    return path


def _tolerance(value: Any, where: str, key: str = "tolerance") -> float:
    if not _is_number(value) or not math.isfinite(value) or value < 0:
        raise ManifestError(f"{where}: field {key!r}: must be a finite number >= 0, got {value!r}")
    return float(value)


def _constants(value: Any, where: str) -> tuple[tuple[str, bool | int | float], ...]:
    """A ``constants`` table: PRISM identifiers to numbers or booleans, as ``check --const`` takes them."""
    if not isinstance(value, dict):
        raise ManifestError(f"{where}: field 'constants': must be a table such as {{ K = 2, p = 0.1 }}, got {value!r}")
    for name, v in value.items():
        if not _CONSTANT_NAME.match(name):
            raise ManifestError(f"{where}: field 'constants': {name!r} is not a PRISM identifier")
        if not (isinstance(v, bool) or _is_number(v) and math.isfinite(v)):
            raise ManifestError(
                f"{where}: field 'constants': value of {name!r} must be a number or a boolean, got {v!r}"
            )
    return tuple(value.items())


def within(got: float, want: float, tolerance: float, rtol: float = 0.0) -> bool:
    """True when ``|got - want| <= max(tolerance, rtol * |want|)``: either tolerance holds.

    numpy's ``isclose`` adds the two instead (``atol + rtol * |want|``), at most twice as wide.
    """
    return abs(got - want) <= max(tolerance, rtol * abs(want))


def _engines(value: Any, where: str) -> tuple[str, ...]:
    ok = isinstance(value, list) and value and all(isinstance(v, str) for v in value)
    if not ok or any(v not in ENGINES for v in value) or len(set(value)) != len(value):
        raise ManifestError(
            f"{where}: field 'engines': must be a non-empty list of distinct names from {list(ENGINES)}, got {value!r}"
        )
    return tuple(e for e in ENGINES if e in value)


def _positive(value: Any, where: str, *, integer: bool) -> float | int:
    good = isinstance(value, int) if integer else _is_number(value) and math.isfinite(value)
    if isinstance(value, bool) or not good or value <= 0:
        kind = "a positive integer" if integer else "a positive number"
        raise ManifestError(f"{where}: must be {kind}, got {value!r}")
    return value


def _expected(table: dict, key: str, label: str) -> float | None:
    if key not in table:
        return None
    value = table[key]
    if not _is_number(value) or not math.isfinite(value):
        raise ManifestError(f"{label}: field {key!r}: must be a finite number, got {value!r}")
    return float(value)


_TOKEN = re.compile(r'"[^"]*"|[A-Za-z_][A-Za-z0-9_]*')


def quote_atoms(spec: str) -> str:
    """``spec`` with every bare atom quoted, as a PRISM property needs: ``F p9`` -> ``F "p9"``.

    Operators and constants (:data:`bmdp_mc.workspace.LTL_KEYWORDS`) and quoted labels stay as they are.
    """
    from .workspace import LTL_KEYWORDS

    return _TOKEN.sub(lambda m: m[0] if m[0][0] == '"' or m[0] in LTL_KEYWORDS else f'"{m[0]}"', spec)


# ---------------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class CaseResult:
    """The outcome of one case.

    ``lower``/``upper`` are the values of the first engine run (native when listed); ``diff`` is the
    largest distance to an expected value (None without expected values); ``constants`` those passed to
    the check; ``storm_lower``,
    ``storm_upper``, ``max_abs_diff`` and ``comparison`` come from ``check``'s cross-check when both
    engines ran.
    """

    name: str
    status: str
    lower: float | None = None
    upper: float | None = None
    expected_lower: float | None = None
    expected_upper: float | None = None
    tolerance: float = DEFAULT_TOLERANCE
    diff: float | None = None
    engines: tuple[str, ...] = ENGINES
    storm_lower: float | None = None
    storm_upper: float | None = None
    max_abs_diff: float | None = None
    comparison: str | None = None
    seconds: float = 0.0
    message: str = ""
    rtol: float = 0.0
    constants: tuple[tuple[str, bool | int | float], ...] = ()

    @property
    def failed(self) -> bool:
        """True when the case counts as a failure."""
        return self.status not in (PASS, UPDATED)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict of the result."""
        return {
            "name": self.name,
            "status": self.status,
            "lower": self.lower,
            "upper": self.upper,
            "expected": {"lower": self.expected_lower, "upper": self.expected_upper},
            "tolerance": self.tolerance,
            "rtol": self.rtol,
            "constants": dict(self.constants),
            "diff": self.diff,
            "engines": list(self.engines),
            "storm_lower": self.storm_lower,
            "storm_upper": self.storm_upper,
            "max_abs_diff": self.max_abs_diff,
            "comparison": self.comparison,
            "seconds": self.seconds,
            "message": self.message,
        }


def judge(case: Case, lower: float, upper: float, *, agree: bool | None = None, **extra: Any) -> CaseResult:
    """The result of a case whose check gave ``lower``/``upper`` (and, with both engines, ``agree``).

    A disagreement of the engines outranks a drift of the values.
    """
    diffs, drifted = [], []
    for key, got, want in (("lower", lower, case.lower), ("upper", upper, case.upper)):
        if want is not None:
            d = abs(got - want)
            diffs.append(d)
            if not within(got, want, case.tolerance, case.rtol):
                bound = max(case.tolerance, case.rtol * abs(want))
                rule = f" (tolerance {case.tolerance:g}, rtol {case.rtol:g})" if case.rtol else ""
                drifted.append(f"{key} {got!r} outside expected {want!r} +- {bound:.3g}{rule} (diff {d:.3g})")
    status, message = PASS, ""
    if drifted:
        status, message = DRIFT, "; ".join(drifted)
    if agree is False:
        status = DISAGREE
        message = (
            f"native [{lower!r}, {upper!r}] and Storm [{extra.get('storm_lower')!r}, {extra.get('storm_upper')!r}] "
            f"differ by {extra.get('max_abs_diff'):.3g} ({extra.get('comparison')})"
            + (f"; {message}" if message else "")
        )
    return CaseResult(
        name=case.name, status=status, lower=lower, upper=upper, expected_lower=case.lower,
        expected_upper=case.upper, tolerance=case.tolerance, rtol=case.rtol, diff=max(diffs) if diffs else None,
        engines=case.engines, message=message, **extra,
    )


def _error(case: Case, exc: Exception, seconds: float = 0.0) -> CaseResult:
    return CaseResult(
        name=case.name, status=ERROR, expected_lower=case.lower, expected_upper=case.upper,
        tolerance=case.tolerance, rtol=case.rtol, engines=case.engines, seconds=seconds,
        message=f"{type(exc).__name__}: {exc}",
    )


def run_case(case: Case, abstraction: Any = None) -> CaseResult:
    """Check one case; ``abstraction`` is the case's abstraction when it has no ``model``.

    Errors raised by checking (bad model, bad property, Storm failures) give an ``error`` result.
    """
    from . import checking

    start = time.perf_counter()
    constants: tuple = ()
    try:
        model = case.model if case.model is not None else abstraction.imdp
        constants = case_constants(case)
        result = checking.check(model, case.checked_property, engine=case.engine, constants=dict(constants),
                                precision=PRECISION)
    except Exception as exc:  # reported per case, never aborts the suite
        return replace(_error(case, exc, time.perf_counter() - start), constants=constants)
    seconds = float(result.seconds.get("total", time.perf_counter() - start))
    if case.engine != "both":
        return judge(case, float(result.lower), float(result.upper), seconds=seconds, constants=constants)
    return judge(
        case, float(result.lower), float(result.upper), agree=result.agrees, constants=constants,
        storm_lower=float(result.storm_lower), storm_upper=float(result.storm_upper),
        max_abs_diff=float(result.max_abs_diff), comparison=str(result.comparison), seconds=seconds,
    )


def case_constants(case: Case) -> tuple[tuple[str, bool | int | float], ...]:
    """The constants a case passes to :func:`bmdp_mc.check`: its own, and those of ``[defaults]`` that its
    model (a PRISM-language file) or its property has; a case's own unused constant stays, and ``check``
    refuses it as a typo."""
    if not case.default_constants:
        return case.constants
    used = _identifiers(case.checked_property)
    if case.model is not None:
        from .checking import FORMATS
        from .io.stormpy_models import import_stormpy, read_prism

        if FORMATS.get(case.model.suffix.lower()) is read_prism:
            used |= {c.name for c in import_stormpy().parse_prism_program(str(case.model)).constants}
    return tuple((k, v) for k, v in case.constants if k not in case.default_constants or k in used)


def _identifiers(text: str) -> set[str]:
    from .errors import PropertyError
    from .state_formula import tokenize

    try:
        return {tok.text for tok in tokenize(text) if tok.kind == "id"}
    except PropertyError:  # check reports it
        return set()


def _build_key(case: Case) -> tuple | None:
    return (str(case.workspace), case.build) if case.workspace is not None else None


def _build_abstraction(workspace: str, build: tuple, jobs: int) -> Any:
    from . import abstraction

    return abstraction.build(workspace, **dict(build), jobs=jobs)


_LOADED: dict[str, Any] = {}


def _run_in_worker(case: Case, abstraction_file: str | None) -> CaseResult:
    """Worker-process entry: load the case's abstraction file (once per process) and run the case."""
    abstraction = None
    if abstraction_file is not None:
        if abstraction_file not in _LOADED:
            from . import abstraction as abstraction_module

            _LOADED[abstraction_file] = abstraction_module.load(abstraction_file)
        abstraction = _LOADED[abstraction_file]
    return run_case(case, abstraction)


@dataclass(frozen=True)
class Run:
    """The results of a manifest run, in manifest order, and the abstractions it built
    (workspace, build options, seconds)."""

    results: tuple[CaseResult, ...]
    builds: tuple[tuple[str, tuple, float], ...] = ()

    @property
    def failed(self) -> int:
        """Number of failed cases."""
        return sum(r.failed for r in self.results)


def run_manifest(manifest: Manifest, *, jobs: int = 1) -> Run:
    """Run every case; with ``jobs > 1`` in that many processes (same results, manifest order).

    Abstractions given by a workspace are built once per distinct (workspace, options), before the
    cases and with ``jobs`` processes, and shared by their cases; one that fails to build makes its
    cases ``error`` results.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    built: dict[tuple, Any] = {}
    builds = []
    for key in dict.fromkeys(k for k in map(_build_key, manifest.cases) if k is not None):
        start = time.perf_counter()
        try:
            built[key] = _build_abstraction(key[0], key[1], jobs)
        except Exception as exc:  # the cases using it report the error
            built[key] = exc
        builds.append((key[0], key[1], time.perf_counter() - start))
    if jobs == 1:
        results = _run_serial(manifest, built)
    else:
        results = _run_parallel(manifest, built, jobs)
    return Run(tuple(results), tuple(builds))


def _run_serial(manifest: Manifest, built: dict[tuple, Any]) -> list[CaseResult]:
    results = []
    for case in manifest.cases:
        target = None
        if case.workspace is not None:
            target = built[_build_key(case)]
        elif case.abstraction is not None:
            key = ("file", str(case.abstraction))
            if key not in built:
                from . import abstraction as abstraction_module

                try:
                    built[key] = abstraction_module.load(case.abstraction)
                except Exception as exc:
                    built[key] = exc
            target = built[key]
        results.append(_error(case, target) if isinstance(target, Exception) else run_case(case, target))
    return results


def _run_parallel(manifest: Manifest, built: dict[tuple, Any], jobs: int) -> list[CaseResult]:
    with tempfile.TemporaryDirectory(prefix="bmdp-regress-") as tmp, ProcessPoolExecutor(
        max_workers=jobs, mp_context=get_context("spawn"), initializer=ignore_sigint
    ) as pool:
        try:
            return _collect(manifest, built, pool, tmp)
        except BaseException:  # Ctrl-C: end the workers now instead of waiting for their cases
            stop_pool(pool)
            raise


def _collect(manifest: Manifest, built: dict[tuple, Any], pool: ProcessPoolExecutor, tmp: str) -> list[CaseResult]:
    """Submit every case to ``pool`` (SIGINT blocked while workers start) and gather the results in order."""
    files: dict[tuple, Any] = {}
    for i, (key, value) in enumerate(built.items()):
        if isinstance(value, Exception):
            files[key] = value
        else:
            files[key] = os.path.join(tmp, f"abstraction{i}.npz")
            value.save(files[key])
    pending = []
    with sigint_blocked():
        for case in manifest.cases:
            key = _build_key(case)
            target = files[key] if key else (str(case.abstraction) if case.abstraction else None)
            pending.append(target if isinstance(target, Exception) else pool.submit(_run_in_worker, case, target))
    results = []
    for case, item in zip(manifest.cases, pending):
        if isinstance(item, Exception):
            results.append(_error(case, item))
            continue
        try:
            results.append(item.result())
        except Exception as exc:  # a crashed worker
            results.append(_error(case, exc))
    return results


def accept_updates(run: Run) -> Run:
    """The run as seen by ``--update``: drifted cases become ``updated`` (their values are now expected)."""
    results = tuple(
        replace(r, status=UPDATED, message=f"expected values updated ({r.message})") if r.status == DRIFT else r
        for r in run.results
    )
    return replace(run, results=results)


# ---------------------------------------------------------------------------------------------- reports
def _num(value: float | None, spec: str = ".9g") -> str:
    return "-" if value is None else format(value, spec)


def format_table(run: Run) -> str:
    """The results as a text table (case, lower, upper, expected, diff, time, status) with failure notes."""
    header = ("case", "lower", "upper", "expected", "diff", "time", "status")
    rows = []
    for r in run.results:
        expected = "-" if r.expected_lower is None and r.expected_upper is None else (
            f"[{_num(r.expected_lower)}, {_num(r.expected_upper)}]"
        )
        status = r.status if r.status in (PASS, UPDATED) else r.status.upper()
        rows.append((r.name, _num(r.lower), _num(r.upper), expected, _num(r.diff, ".1e"), f"{r.seconds:.2f}s", status))
    widths = [max(len(row[i]) for row in (header, *rows)) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in (header, *rows)]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for ws, build, seconds in run.builds:
        opts = ", ".join(f"{k}={v}" for k, v in build)
        lines.append(f"abstraction of {ws}{f' ({opts})' if opts else ''} built in {seconds:.2f}s")
    for r in run.results:
        if r.message:
            lines.append(f"{r.name}: {r.status}: {r.message}")
    n, failed = len(run.results), run.failed
    lines.append(f"{n} case{'s' if n != 1 else ''}: {n - failed} passed, {failed} failed")
    return "\n".join(lines)


def results_json(manifest: Manifest, run: Run) -> dict[str, Any]:
    """A JSON-ready summary of a run: the manifest, counts and the per-case results."""
    return {
        "manifest": str(manifest.path),
        "cases": [r.to_json() for r in run.results],
        "passed": len(run.results) - run.failed,
        "failed": run.failed,
        "abstractions": [
            {"workspace": ws, **dict(build), "seconds": seconds} for ws, build, seconds in run.builds
        ],
    }


def junit_xml(manifest: Manifest, run: Run) -> str:
    """JUnit XML of a run: one testsuite (the manifest), one testcase per case.

    Drifts and disagreements are ``failure`` elements, checking errors ``error`` elements.
    """
    failures = sum(r.status in (DRIFT, DISAGREE) for r in run.results)
    errors = sum(r.status == ERROR for r in run.results)
    total = sum(r.seconds for r in run.results)
    counts = {"tests": str(len(run.results)), "failures": str(failures), "errors": str(errors), "time": f"{total:.3f}"}
    root = ET.Element("testsuites", {"name": "bmdp-mc regress", **counts})
    suite = ET.SubElement(root, "testsuite", {"name": manifest.name, "skipped": "0", **counts})
    cases = {c.name: c for c in manifest.cases}
    for r in run.results:
        tc = ET.SubElement(suite, "testcase", {"name": r.name, "classname": f"regress.{manifest.name}", "time": f"{r.seconds:.3f}"})
        if r.failed:
            tag = "error" if r.status == ERROR else "failure"
            ET.SubElement(tc, tag, {"message": r.message, "type": r.status}).text = r.message
        case = cases[r.name]
        consts = ",".join(f"{k}={str(v).lower() if isinstance(v, bool) else v!r}" for k, v in r.constants)
        ET.SubElement(tc, "system-out").text = (
            f"{case.source}\n{case.checked_property}\n" + (f"constants: {consts}\n" if consts else "")
            + f"engines: {', '.join(r.engines)}\n"
            f"lower = {r.lower!r}\nupper = {r.upper!r}"
            + (f"\nstorm: [{r.storm_lower!r}, {r.storm_upper!r}] ({r.comparison})" if r.storm_lower is not None else "")
        )
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ---------------------------------------------------------------------------------------------- --update
_CASE_HEADER = re.compile(r"\s*\[\[\s*case\s*\]\]\s*(#.*)?$")
_ANY_HEADER = re.compile(r"\s*\[")
_KEY_LINE = re.compile(r"(?P<head>\s*(?P<key>lower|upper)\s*=\s*)(?P<value>[^#\s]+)(?P<tail>.*)$", re.S)
_ASSIGNMENT = re.compile(r"\s*[A-Za-z0-9_\"'.-]+\s*=")


def _case_blocks(lines: list[str]) -> list[tuple[int, int]]:
    """(start, end) line ranges of the ``[[case]]`` tables, header excluded, outside multi-line strings."""
    blocks, start, in_string = [], None, None
    for i, line in enumerate(lines):
        if in_string is None and _ANY_HEADER.match(line):
            if start is not None:
                blocks.append((start, i))
                start = None
            if _CASE_HEADER.match(line):
                start = i + 1
        for quote in ('"""', "'''"):
            if (in_string in (None, quote)) and line.count(quote) % 2:
                in_string = None if in_string == quote else quote
    if start is not None:
        blocks.append((start, len(lines)))
    return blocks


def _complete(line: str) -> bool:
    """True when ``line`` is a whole key/value pair by itself (not the first line of a multi-line value)."""
    try:
        tomllib.loads(line)
    except tomllib.TOMLDecodeError:
        return False
    return True


def updated_text(manifest: Manifest, values: Mapping[str, Mapping[str, float]]) -> str:
    """The manifest text with the expected values ``values[case name][key]`` (key ``lower``/``upper``) set.

    Only those lines change (or, when missing, are inserted after the case's last key); everything
    else, comments and order included, is kept. The result is re-parsed and compared with the
    intended data; a manifest this cannot rewrite safely raises :class:`ManifestError`.
    """
    lines = manifest.text.splitlines(keepends=True)
    blocks = _case_blocks(lines)
    if len(blocks) != len(manifest.cases):
        raise ManifestError(f"{manifest.path}: --update needs one '[[case]]' header line per case")
    newline = "\r\n" if "\r\n" in manifest.text else "\n"
    inserts: list[tuple[int, str]] = []
    for case, (start, end) in zip(manifest.cases, blocks):
        new = values.get(case.name, {})
        found: dict[str, int] = {}
        last = start - 1
        for i in range(start, end):
            m = _KEY_LINE.match(lines[i])
            if m and m["key"] not in found:
                found[m["key"]] = i
                if m["key"] in new:
                    lines[i] = f"{m['head']}{new[m['key']]!r}{m['tail']}"
            if _ASSIGNMENT.match(lines[i]) and _complete(lines[i]):
                last = i
        for key in ("lower", "upper"):
            if key in new and key not in found:
                at = found["lower"] if key == "upper" and "lower" in found else last
                indent = re.match(r"\s*", lines[at] if at >= start else "")[0]
                inserts.append((at + 1, f"{indent}{key} = {new[key]!r}{newline}"))
                found[key] = at
    for at, _, text in sorted(((at, seq, text) for seq, (at, text) in enumerate(inserts)), reverse=True):
        if at > 0 and not lines[at - 1].endswith(("\n", "\r")):
            lines[at - 1] += newline
        lines.insert(at, text)
    result = "".join(lines)
    _verify_update(manifest, result, values)
    return result


def update_values(run: Run) -> dict[str, dict[str, float]]:
    """What ``--update`` writes: per case, the current value of each expected value that is missing
    or outside its tolerance (values within tolerance, e.g. hand-worked ones, are kept)."""
    out: dict[str, dict[str, float]] = {}
    for r in run.results:
        if r.lower is None or r.upper is None:
            continue
        keys = {
            key: got
            for key, got, want in (("lower", r.lower, r.expected_lower), ("upper", r.upper, r.expected_upper))
            if want is None or not within(got, want, r.tolerance, r.rtol)
        }
        if keys:
            out[r.name] = keys
    return out


def _verify_update(manifest: Manifest, text: str, values: Mapping[str, Mapping[str, float]]) -> None:
    want = {**manifest.raw, "case": [dict(t) for t in manifest.raw["case"]]}
    for table in want["case"]:
        table.update(values.get(table["name"], {}))
    try:
        got = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        got = None
    if got != want:
        raise ManifestError(f"{manifest.path}: --update could not rewrite the expected values safely; edit them by hand")
