"""The schema of regression manifests: :func:`load_manifest` reads and validates one into a
:class:`Manifest` of :class:`Case` s (see :mod:`bmdp_mc.regress` for the format)."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from ..errors import BmdpError
from ..textfile import read_text

__all__ = ["CASE_ENGINES", "DEFAULT_TOLERANCE", "CASE_KEYS", "ManifestError", "Case", "Manifest", "load_manifest",
           "parse_manifest", "quote_atoms", "within"]

#: Engine names a case may list.
CASE_ENGINES: tuple[str, ...] = ("native", "storm")
#: Absolute tolerance of expected values when the manifest sets none.
DEFAULT_TOLERANCE = 1e-6
#: Keys a ``[[case]]`` table may have.
CASE_KEYS: tuple[str, ...] = (
    "name", "model", "property", "abstraction", "workspace", "density", "triangles", "directions", "spec",
    "lower", "upper", "tolerance", "rtol", "engines", "constants",
)
_DEFAULT_KEYS = ("tolerance", "rtol", "engines", "constants")
_CONSTANT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_TOP_KEYS = ("defaults", "case")
_BUILD_KEYS = ("density", "triangles", "directions")


class ManifestError(BmdpError, ValueError):
    """A regression manifest is malformed; the message names the file, the case and the field."""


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
    engines: tuple[str, ...] = CASE_ENGINES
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
        "engines": _engines(defaults.get("engines", list(CASE_ENGINES)), here),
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


def _engines(value: Any, where: str) -> tuple[str, ...]:
    ok = isinstance(value, list) and value and all(isinstance(v, str) for v in value)
    if not ok or any(v not in CASE_ENGINES for v in value) or len(set(value)) != len(value):
        raise ManifestError(
            f"{where}: field 'engines': must be a non-empty list of distinct names from {list(CASE_ENGINES)}, got {value!r}"
        )
    return tuple(e for e in CASE_ENGINES if e in value)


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
    from ..workspace import LTL_KEYWORDS

    return _TOKEN.sub(lambda m: m[0] if m[0][0] == '"' or m[0] in LTL_KEYWORDS else f'"{m[0]}"', spec)


def within(got: float, want: float, tolerance: float, rtol: float = 0.0) -> bool:
    """True when ``|got - want| <= max(tolerance, rtol * |want|)``: either tolerance holds.

    numpy's ``isclose`` adds the two instead (``atol + rtol * |want|``), at most twice as wide.
    """
    return abs(got - want) <= max(tolerance, rtol * abs(want))
