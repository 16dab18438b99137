"""Judging a case: its values against the expected ones (:func:`within` the tolerances) and the engines'
agreement, as a :class:`CaseResult`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .manifest import CASE_ENGINES, DEFAULT_TOLERANCE, Case, within

__all__ = ["PASS", "UPDATED", "DRIFT", "DISAGREE", "ERROR", "CaseResult", "judge", "error_result"]

#: Case statuses; every status but ``pass`` and ``updated`` is a failure.
PASS, UPDATED, DRIFT, DISAGREE, ERROR = "pass", "updated", "drift", "disagree", "error"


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
    engines: tuple[str, ...] = CASE_ENGINES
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


def error_result(case: Case, exc: Exception, seconds: float = 0.0) -> CaseResult:
    """The result of a case whose check (or whose abstraction) raised ``exc``."""
    return CaseResult(
        name=case.name, status=ERROR, expected_lower=case.lower, expected_upper=case.upper,
        tolerance=case.tolerance, rtol=case.rtol, engines=case.engines, seconds=seconds,
        message=f"{type(exc).__name__}: {exc}",
    )
