"""Regression manifests: suites of models and properties whose values must not drift.

A manifest is a TOML file (see docs/regression.md)::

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

The package: :mod:`.manifest` (the schema), :mod:`.running` (running the cases), :mod:`.judging` (values
against expectations), :mod:`.reports` (text, JSON, JUnit XML) and :mod:`.update` (``--update``).
"""

from .judging import CaseResult, judge
from .manifest import (CASE_ENGINES, CASE_KEYS, DEFAULT_TOLERANCE, Case, Manifest, ManifestError, load_manifest,
                       parse_manifest, quote_atoms, within)
from .reports import format_results, junit_xml, results_json
from .running import PRECISION, Run, case_constants, run_case, run_manifest
from .update import accept_updates, update_values, updated_text

__all__ = [
    "ManifestError", "Case", "Manifest", "CaseResult", "Run", "accept_updates", "quote_atoms", "load_manifest",
    "parse_manifest", "run_manifest", "run_case", "case_constants", "format_results", "junit_xml", "updated_text",
    "update_values", "results_json", "CASE_ENGINES", "DEFAULT_TOLERANCE", "PRECISION", "judge", "within", "CASE_KEYS",
]
