"""Running a manifest: every case checked (its abstraction built or loaded once), serially or in worker
processes, into a :class:`Run` of :class:`~.judging.CaseResult` s."""

from __future__ import annotations

import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from multiprocessing import get_context
from typing import Any

from ..parallel import ignore_sigint, sigint_blocked, stop_pool
from .judging import CaseResult, error_result, judge
from .manifest import Case, Manifest

__all__ = ["PRECISION", "Run", "run_manifest", "run_case", "case_constants"]

#: Certified relative precision of the native values of a case: a thousand times inside the default
#: tolerance, so that values and ``--update`` keep their digits, and still within what double precision
#: certifies on slowly mixing abstractions (rounding, added up over the expected time in the transient
#: states, about 1e-10 relative on the corridor abstraction: at 1e-10, interval iteration runs for tens of
#: seconds into its iteration limit there).
PRECISION = 1e-9


def run_case(case: Case, abstraction: Any = None) -> CaseResult:
    """Check one case; ``abstraction`` is the case's abstraction when it has no ``model``.

    Errors raised by checking (bad model, bad property, Storm failures) give an ``error`` result.
    """
    from .. import checking

    start = time.perf_counter()
    constants: tuple = ()
    try:
        model = case.model if case.model is not None else abstraction.imdp
        constants = case_constants(case)
        result = checking.check(model, case.checked_property, engine=case.engine, constants=dict(constants),
                                precision=PRECISION)
    except Exception as exc:  # reported per case, never aborts the suite
        return replace(error_result(case, exc, time.perf_counter() - start), constants=constants)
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
        from ..checking import READERS
        from ..io.stormpy_models import import_stormpy, read_prism

        if READERS.get(case.model.suffix.lower()) is read_prism:
            used |= {c.name for c in import_stormpy().parse_prism_program(str(case.model)).constants}
    return tuple((k, v) for k, v in case.constants if k not in case.default_constants or k in used)


def _identifiers(text: str) -> set[str]:
    from ..errors import PropertyError
    from ..state_formula import tokenize

    try:
        return {tok.text for tok in tokenize(text) if tok.kind == "id"}
    except PropertyError:  # check reports it
        return set()


def _build_key(case: Case) -> tuple | None:
    return (str(case.workspace), case.build) if case.workspace is not None else None


def _build_abstraction(workspace: str, build: tuple, jobs: int) -> Any:
    from .. import abstraction

    return abstraction.build(workspace, **dict(build), jobs=jobs)


_LOADED: dict[str, Any] = {}


def _run_in_worker(case: Case, abstraction_file: str | None) -> CaseResult:
    """Worker-process entry: load the case's abstraction file (once per process) and run the case."""
    abstraction = None
    if abstraction_file is not None:
        if abstraction_file not in _LOADED:
            from .. import abstraction as abstraction_module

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
                from .. import abstraction as abstraction_module

                try:
                    built[key] = abstraction_module.load(case.abstraction)
                except Exception as exc:
                    built[key] = exc
            target = built[key]
        results.append(error_result(case, target) if isinstance(target, Exception) else run_case(case, target))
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
            results.append(error_result(case, item))
            continue
        try:
            results.append(item.result())
        except Exception as exc:  # a crashed worker
            results.append(error_result(case, exc))
    return results
