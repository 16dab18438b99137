"""Regression manifests for PRISM users: ``constants`` (as ``check --const``), a relative tolerance ``rtol``
beside the absolute one, and expected intervals copied from PRISM whose ends are out of order by rounding."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import pytest

from bmdp_mc import regress
from bmdp_mc.cli import main
from bmdp_mc.regress import ManifestError

ROOT = Path(__file__).resolve().parent.parent
COIN = ROOT / "models/examples/interval_coin.prism"
GRID = ROOT / "models/examples/robot_grid.prism"


def coin_values(k: int) -> tuple[float, float]:
    """Pmax=? [F "heads"] of the coin model, 1 / (1 + r^K) with r = 11/9 (lower) and 9/11 (upper)."""
    return tuple(float(1 / (1 + r**k)) for r in (Fraction(11, 9), Fraction(9, 11)))


def manifest(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "suite.toml"
    path.write_text(text)
    return path


def parse(tmp_path: Path, text: str) -> regress.Manifest:
    return regress.load_manifest(manifest(tmp_path, text))


COIN_CASE = f"""
[[case]]
name = "coin"
model = "{COIN}"
property = 'Pmax=? [F "heads"]'
"""


# ---------------------------------------------------------------------------------------------- parsing
def test_constants_merge_with_defaults(tmp_path):
    m = parse(tmp_path, "[defaults]\nconstants = { K = 2, p = 0.5 }\n" + COIN_CASE + "constants = { K = 3, b = true }\n"
              + COIN_CASE.replace('"coin"', '"plain"'))
    own, plain = m.cases
    assert dict(own.constants) == {"K": 3, "p": 0.5, "b": True} and own.default_constants == {"p"}
    assert dict(plain.constants) == {"K": 2, "p": 0.5} and plain.default_constants == {"K", "p"}


@pytest.mark.parametrize("extra, fragment", [
    ("constants = 2\n", "case 'coin': field 'constants': must be a table"),
    ("constants = { K = 'two' }\n", "case 'coin': field 'constants': value of 'K' must be a number or a boolean"),
    ("constants = { K = nan }\n", "value of 'K' must be a number or a boolean, got nan"),
    ('constants = { "2K" = 1 }\n', "case 'coin': field 'constants': '2K' is not a PRISM identifier"),
    ("rtol = -1e-5\n", "case 'coin': field 'rtol': must be a finite number >= 0"),
    ("lower = 0.5\nupper = 0.4\n", "expected lower 0.5 > expected upper 0.4 by more than the tolerance"),
    ("lower = 0.13834108414080665\nupper = 0.13834108414080662\ntolerance = 0\n", "expected lower 0.13834108414080665"),
])
def test_bad_fields_name_case_and_field(tmp_path, extra, fragment):
    with pytest.raises(ManifestError) as info:
        parse(tmp_path, COIN_CASE + extra)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_constants_only_with_a_model(tmp_path):
    (tmp_path / "w.json").write_text("{}")
    with pytest.raises(ManifestError, match="case 'ws': field 'constants': only allowed with 'model'"):
        parse(tmp_path, '[[case]]\nname = "ws"\nworkspace = "w.json"\nspec = "F p1"\nconstants = { K = 2 }\n')
    with pytest.raises(ManifestError, match=r"\[defaults\]: field 'constants': must be a table"):
        parse(tmp_path, "[defaults]\nconstants = [1]\n" + COIN_CASE)


def test_interval_ends_out_of_order_by_rounding_are_accepted(tmp_path):
    """PRISM prints crowds' point value as lower 0.13834108414080665, upper 0.13834108414080662."""
    (case,) = parse(tmp_path, COIN_CASE + "lower = 0.13834108414080665\nupper = 0.13834108414080662\n").cases
    assert (case.lower, case.upper) == (0.13834108414080665, 0.13834108414080662)
    assert regress.judge(case, 0.1383410841408066, 0.1383410841408066).status == "pass"
    (rel,) = parse(tmp_path, COIN_CASE + "lower = 0.13834108414080665\nupper = 0.13834108414080662\nrtol = 1e-12\n").cases
    assert rel.tolerance == 0.0  # rtol alone: no absolute default


# ---------------------------------------------------------------------------------------------- rtol
def test_rtol_alone_judges_small_probabilities_relative_to_their_size(tmp_path):
    """Storm's brp Pmin [F "error"] is 2.5596e-10; 3.9997e-12 (98 % off) passes an absolute 1e-6, not rtol."""
    text = COIN_CASE + "lower = 2.5596e-10\nupper = 2.5596e-10\n"
    (absolute,) = parse(tmp_path, text).cases
    (relative,) = parse(tmp_path, text + "rtol = 1e-5\n").cases
    (either,) = parse(tmp_path, text + "rtol = 1e-5\ntolerance = 1e-9\n").cases
    assert (absolute.tolerance, absolute.rtol) == (1e-6, 0.0) and (relative.tolerance, relative.rtol) == (0.0, 1e-5)
    assert regress.judge(absolute, 3.9997e-12, 3.9997e-12).status == "pass"
    drift = regress.judge(relative, 3.9997e-12, 2.5596e-10)
    assert drift.status == "drift" and drift.message.startswith("lower 3.9997e-12 outside expected 2.5596e-10 +- 2.56e-15")
    assert "rtol 1e-05" in drift.message and "upper" not in drift.message
    assert regress.judge(relative, 2.55962e-10, 2.55958e-10).status == "pass"  # 7.8e-6 relative
    assert regress.judge(relative, 2.5597e-10, 2.5596e-10).status == "drift"  # 3.9e-5 relative
    assert regress.judge(either, 3.9997e-12, 3.9997e-12).status == "pass"  # the absolute 1e-9 holds


def test_within_is_either_tolerance():
    assert regress.within(1.1, 1.0, 0.0, 0.1 + 1e-12) and not regress.within(1.1, 1.0, 0.05, 0.05)
    assert regress.within(1.1, 1.0, 0.1 + 1e-12, 0.0) and regress.within(0.0, 0.0, 0.0, 0.0)
    assert not regress.within(1e-300, 0.0, 0.0, 1.0)  # relative to 0: only exact


def test_update_keeps_values_within_rtol(tmp_path):
    m = parse(tmp_path, COIN_CASE + "lower = 1.00001e-8\nupper = 2e-8\nrtol = 1e-5\n")
    run = regress.Run((regress.judge(m.cases[0], 1e-8, 2.1e-8),))
    assert regress.update_values(run) == {"coin": {"upper": 2.1e-8}}


# ---------------------------------------------------------------------------------------------- real runs
def test_constants_and_rtol_through_the_cli(tmp_path, capsys):
    """Exact answers 81/202, 121/202 (K = 2 from the defaults) and 729/2060, 1331/2060 (the case's K = 3),
    both engines, relative tolerance 2e-6 (native values are certified to 1e-6 relative at worst); the grid
    has no K and gets none."""
    (lo2, hi2), (lo3, hi3) = coin_values(2), coin_values(3)
    assert (lo2, hi2) == (81 / 202, 121 / 202) and (lo3, hi3) == (729 / 2060, 1331 / 2060)
    path = manifest(tmp_path, f"""\
[defaults]
rtol = 2e-6
constants = {{ K = 2 }}

[[case]]
name = "coin-2"
model = "{COIN}"
property = 'Pmax=? [F "heads"]'
lower = {lo2!r}
upper = {hi2!r}

[[case]]
name = "coin-3"
model = "{COIN}"
property = 'Pmax=? [F "heads"]'
constants = {{ K = 3 }}
lower = {lo3!r}
upper = {hi3!r}

[[case]]
name = "coin-property-constant"
model = "{COIN}"
property = 'Pmax=? [F<=T "heads"]'
constants = {{ T = 2 }}
lower = 0.2025
upper = 0.3025

[[case]]
name = "grid"
model = "{GRID}"
property = 'Pmax=? [F "goal"]'
lower = 0.7777777777777778
upper = 0.9444444444444444
""")
    assert main(["regress", str(path), "--json"]) == 0
    cases = {c["name"]: c for c in json.loads(capsys.readouterr().out)["cases"]}
    assert {name: c["status"] for name, c in cases.items()} == dict.fromkeys(cases, "pass")
    assert cases["coin-2"]["constants"] == {"K": 2} and cases["coin-3"]["constants"] == {"K": 3}
    assert cases["coin-property-constant"]["constants"] == {"K": 2, "T": 2}
    assert cases["grid"]["constants"] == {} and cases["grid"]["rtol"] == 2e-6 and cases["grid"]["tolerance"] == 0.0
    assert cases["coin-3"]["lower"] == pytest.approx(lo3, rel=2e-6)


def test_missing_or_unused_constants_are_case_errors(tmp_path, capsys):
    path = manifest(tmp_path, COIN_CASE + COIN_CASE.replace('"coin"', '"typo"') + "constants = { K = 2, Z = 1 }\n")
    assert main(["regress", str(path), "--json"]) == 1
    cases = {c["name"]: c for c in json.loads(capsys.readouterr().out)["cases"]}
    assert cases["coin"]["status"] == "error" and "undefined constant K" in cases["coin"]["message"]
    assert cases["typo"]["status"] == "error" and "constant 'Z' is not used" in cases["typo"]["message"]


def test_junit_report_never_overwrites_the_manifest(tmp_path, capsys):
    path = manifest(tmp_path, COIN_CASE + "constants = { K = 2 }\n")
    before = path.read_text()
    assert main(["regress", str(path), "--junit", str(path)]) == 2
    assert "is the input" in capsys.readouterr().err and path.read_text() == before
    report = tmp_path / "report.xml"
    assert main(["regress", str(path), "--junit", str(report), "--update"]) == 0
    assert "constants: K=2" in report.read_text()
    assert "lower = 0.40099" in path.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.xml", "suite.toml"]  # no temporary files left
