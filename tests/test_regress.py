"""Regression manifests: parsing and validation, --update rewriting, reports, and real runs."""

from __future__ import annotations

import json
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from bmdp_mc import regress
from bmdp_mc.regress import CaseResult, ManifestError, Run

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    """Write a manifest next to an (empty) model file ``a.prism`` and return its path."""
    (tmp_path / "a.prism").write_text("mdp\n")
    (tmp_path / "w.json").write_text("{}")
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = """\
# suite header comment
[defaults]
tolerance = 1e-4

[[case]]
name = "one"   # the first case
model = "a.prism"
property = 'Pmax=? [F "goal"]'
lower = 0.25
upper = 0.5   # keep me

[[case]]
name = "two"
workspace = "w.json"
density = 50
triangles = 40
spec = "(!p9 U p1) & F p9"
engines = ["native"]
tolerance = 0
"""


# ---------------------------------------------------------------------------------------------- parsing
def test_parse_good_manifest(tmp_path):
    m = regress.load_manifest(write(tmp_path, GOOD))
    one, two = m.cases
    assert one.name == "one" and one.model == (tmp_path / "a.prism").resolve()
    assert (one.lower, one.upper, one.tolerance, one.engines, one.engine) == (0.25, 0.5, 1e-4, ("native", "storm"), "both")
    assert one.checked_property == 'Pmax=? [F "goal"]'
    assert two.workspace == (tmp_path / "w.json").resolve() and two.model is None
    assert two.build == (("density", 50), ("triangles", 40))
    assert (two.lower, two.upper, two.tolerance, two.engine) == (None, None, 0.0, "native")
    assert two.checked_property == 'Pmax=? [(!"p9" U "p1") & F "p9"]'


def test_default_engines_and_tolerance(tmp_path):
    m = regress.load_manifest(write(tmp_path, '[[case]]\nname="x"\nmodel="a.prism"\nproperty="P"\n'))
    assert m.cases[0].engines == ("native", "storm") and m.cases[0].tolerance == regress.DEFAULT_TOLERANCE


def test_quote_atoms_keeps_operators_and_quoted_labels():
    assert regress.quote_atoms('F(p1 & X F p9) & G !"bad" U true') == 'F("p1" & X F "p9") & G !"bad" U true'


CASE = '[[case]]\nname = "c1"\nmodel = "a.prism"\nproperty = "Pmax=? [F \\"g\\"]"\n'


@pytest.mark.parametrize(
    "extra, fragment",
    [
        ("colour = 1\n", "case 'c1': unknown field 'colour'"),
        ("tolerance = -1\n", "case 'c1': field 'tolerance': must be a finite number >= 0, got -1"),
        ("tolerance = 'small'\n", "case 'c1': field 'tolerance'"),
        ("tolerance = nan\n", "case 'c1': field 'tolerance'"),
        ("lower = '0.5'\n", "case 'c1': field 'lower': must be a finite number"),
        ("upper = true\n", "case 'c1': field 'upper': must be a finite number"),
        ("lower = 0.6\nupper = 0.5\n", "case 'c1': field 'lower': expected lower 0.6 > expected upper 0.5"),
        ("engines = ['prism']\n", "case 'c1': field 'engines'"),
        ("engines = []\n", "case 'c1': field 'engines'"),
        ("engines = ['native', 'native']\n", "case 'c1': field 'engines'"),
        ("engines = 'native'\n", "case 'c1': field 'engines'"),
        ("density = 10\n", "case 'c1': field 'density': only allowed with 'workspace'"),
        ("spec = 'F p1'\n", "case 'c1': field 'spec': not allowed with 'model'"),
        ("abstraction = 'a.prism'\n", "case 'c1': needs exactly one of fields 'model', 'abstraction', 'workspace'"),
    ],
)
def test_bad_case_fields_name_case_and_field(tmp_path, extra, fragment):
    with pytest.raises(ManifestError) as info:
        regress.load_manifest(write(tmp_path, CASE + extra))
    assert fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ('[[case]]\nname = "c1"\nmodel = "missing.prism"\nproperty = "P"\n', "case 'c1': field 'model': file not found: missing.prism"),
        ('[[case]]\nname = "c1"\nmodel = "a.prism"\n', "case 'c1': field 'property': required with 'model'"),
        ('[[case]]\nname = "c1"\nworkspace = "w.json"\n', "case 'c1': field 'spec': required with 'workspace'"),
        ('[[case]]\nname = "c1"\nworkspace = "w.json"\nspec = "F p1"\ntriangles = 2.5\n', "case 'c1': field 'triangles': must be a positive integer"),
        ('[[case]]\nname = "c1"\nworkspace = "w.json"\nspec = "F p1"\ndensity = 0\n', "case 'c1': field 'density': must be a positive number"),
        ('[[case]]\nmodel = "a.prism"\nproperty = "P"\n', "case #1: field 'name': required"),
        (CASE + CASE, "case 'c1': field 'name': duplicate case name"),
        (CASE + '[[case]]\nname = "c2"\nmodel = "a.prism"\nproperty = ""\n', "case 'c2': field 'property': must be a non-empty string"),
        ("title = 'x'\n" + CASE, "unknown top-level key 'title'"),
        ("[defaults]\ntolerance = -0.1\n" + CASE, "[defaults]: field 'tolerance'"),
        ("[defaults]\nspeed = 1\n" + CASE, "[defaults]: unknown key 'speed'"),
        ("# nothing\n", "no cases"),
        ("[[case]\n", "invalid TOML"),
    ],
)
def test_bad_manifests(tmp_path, text, fragment):
    with pytest.raises(ManifestError) as info:
        regress.load_manifest(write(tmp_path, text))
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_missing_manifest(tmp_path):
    with pytest.raises(ManifestError, match="manifest not found"):
        regress.load_manifest(tmp_path / "nope.toml")


# ---------------------------------------------------------------------------------------------- judging
def test_judge_pass_drift_and_disagree(tmp_path):
    one, two = regress.load_manifest(write(tmp_path, GOOD)).cases
    ok = regress.judge(one, 0.25005, 0.49995)
    assert ok.status == "pass" and not ok.failed and ok.diff == pytest.approx(5e-5)
    drift = regress.judge(one, 0.25, 0.5002)
    assert drift.status == "drift" and drift.failed and "upper 0.5002 outside expected 0.5" in drift.message
    disagree = regress.judge(
        one, 0.25, 0.5, agree=False, storm_lower=0.2, storm_upper=0.5, max_abs_diff=0.05, comparison="unbounded"
    )
    assert disagree.status == "disagree" and "differ by 0.05 (unbounded)" in disagree.message
    # no expected values: nothing can drift; tolerance 0 is exact
    assert regress.judge(two, 0.1, 0.2).status == "pass" and regress.judge(two, 0.1, 0.2).diff is None


# ---------------------------------------------------------------------------------------------- --update
def test_update_rewrites_only_expected_lines(tmp_path):
    m = regress.load_manifest(write(tmp_path, GOOD))
    text = regress.updated_text(m, {"one": {"lower": 0.125, "upper": 0.75}, "two": {"lower": 0.3, "upper": 0.9000000000000001}})
    old, new = GOOD.splitlines(), text.splitlines()
    changed = [(a, b) for a, b in zip(old, new) if a != b]
    assert changed == [("lower = 0.25", "lower = 0.125"), ("upper = 0.5   # keep me", "upper = 0.75   # keep me")]
    # case two had no expected values: inserted after its last key, in its table
    assert new[len(old):] == ["lower = 0.3", "upper = 0.9000000000000001"]
    again = regress.parse_manifest(text, m.path)
    assert [(c.lower, c.upper) for c in again.cases] == [(0.125, 0.75), (0.3, 0.9000000000000001)]
    assert again.cases[1].tolerance == 0.0 and again.cases[1].engines == ("native",)


def test_update_inserts_inside_case_before_next_table_and_after_multiline_values(tmp_path):
    text = (
        '[[case]]\nname = "a"\nmodel = "a.prism"\nproperty = """Pmax=? [F "g"]"""\n'
        'engines = [\n  "native",\n]\n\n# about b\n[[case]]\nname = "b"\nmodel = "a.prism"\nproperty = "P"\nupper = 1\n'
    )
    m = regress.load_manifest(write(tmp_path, text))
    out = regress.updated_text(m, {"a": {"lower": 0.5, "upper": 0.5}, "b": {"lower": 0.0, "upper": 1.0}})
    data = tomllib.loads(out)["case"]
    assert (data[0]["lower"], data[0]["upper"], data[1]["lower"], data[1]["upper"]) == (0.5, 0.5, 0.0, 1.0)
    assert data[0]["engines"] == ["native"] and "# about b\n[[case]]" in out


def test_update_only_named_cases(tmp_path):
    m = regress.load_manifest(write(tmp_path, GOOD))
    assert regress.updated_text(m, {}) == GOOD
    out = regress.updated_text(m, {"two": {"lower": 0.5, "upper": 0.5}})
    assert tomllib.loads(out)["case"][0] == tomllib.loads(GOOD)["case"][0]


def test_update_single_keys_and_what_update_writes(tmp_path):
    m = regress.load_manifest(write(tmp_path, GOOD))
    out = regress.updated_text(m, {"one": {"upper": 0.625}, "two": {"upper": 0.5}})
    one, two = tomllib.loads(out)["case"]
    assert (one["lower"], one["upper"], "lower" in two, two["upper"]) == (0.25, 0.625, False, 0.5)
    assert "upper = 0.625   # keep me" in out
    one_case, two_case = m.cases
    run = Run((regress.judge(one_case, 0.25004, 0.75), regress.judge(two_case, 0.1, 0.2)))
    # one: lower is within its tolerance and kept (e.g. a hand-worked value), upper drifted; two: none yet
    assert regress.update_values(run) == {"one": {"upper": 0.75}, "two": {"lower": 0.1, "upper": 0.2}}
    updated = regress.accept_updates(run).results
    assert [r.status for r in updated] == ["updated", "pass"] and not any(r.failed for r in updated)


def test_update_refuses_inline_case_arrays(tmp_path):
    m = regress.load_manifest(write(tmp_path, 'case = [{name = "a", model = "a.prism", property = "P"}]\n'))
    with pytest.raises(ManifestError, match="one '\\[\\[case\\]\\]' header line per case"):
        regress.updated_text(m, {"a": {"lower": 0.5}})


# ---------------------------------------------------------------------------------------------- reports
def _fake_run(tmp_path) -> tuple[regress.Manifest, Run]:
    m = regress.load_manifest(write(tmp_path, GOOD))
    one, two = m.cases
    results = (
        regress.judge(one, 0.25, 0.9, seconds=0.5),
        CaseResult(name="two", status="error", engines=two.engines, message="ModelLoadError: bad <file> & \"x\""),
    )
    return m, Run(results)


def test_table_columns_and_statuses(tmp_path):
    m, run = _fake_run(tmp_path)
    table = regress.format_results(run).splitlines()
    assert table[0].split() == ["case", "lower", "upper", "expected", "diff", "time", "status"]
    assert table[2].split() == ["one", "0.25", "0.9", "[0.25,", "0.5]", "4.0e-01", "0.50s", "DRIFT"]
    assert table[3].split() == ["two", "-", "-", "-", "-", "0.00s", "ERROR"]
    assert table[-1] == "2 cases: 0 passed, 2 failed"


def test_junit_parses_and_counts(tmp_path):
    m, run = _fake_run(tmp_path)
    root = ET.fromstring(regress.junit_xml(m, run))
    suite = root.find("testsuite")
    assert (suite.get("name"), suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("m", "2", "1", "1")
    one, two = suite.findall("testcase")
    assert one.get("name") == "one" and "upper 0.9 outside expected 0.5" in one.find("failure").get("message")
    assert two.find("error").get("message") == 'ModelLoadError: bad <file> & "x"' and two.find("failure") is None


def test_results_json(tmp_path):
    m, run = _fake_run(tmp_path)
    data = regress.results_json(m, run)
    assert (data["passed"], data["failed"]) == (0, 2)
    assert data["cases"][0]["expected"] == {"lower": 0.25, "upper": 0.5} and data["cases"][1]["status"] == "error"


# ---------------------------------------------------------------------------------------------- runs
EXAMPLES = ROOT / "models" / "examples"
DATA = ROOT / "tests" / "data" / "regress"

PASSING = f"""\
# two bundled examples, cross-checked with Storm
[[case]]
name = "robot-grid"
model = "{EXAMPLES / 'robot_grid.prism'}"
property = 'Pmax=? [F "goal"]'
lower = {7 / 9!r}   # 0.7 / 0.9, see the model's comment
upper = {17 / 18!r}

[[case]]
name = "zero-lower-bound"
model = "{EXAMPLES / 'zero_lower_bound.drn'}"
property = 'Pmax=? [F "goal"]'
lower = 0.3
upper = 1.0
"""


def cli(*args: str) -> int:
    from bmdp_mc.cli import main

    return main(["regress", *map(str, args)])


def rows(out: str) -> dict[str, list[str]]:
    """Table rows of the CLI output by case name."""
    lines = out.splitlines()
    end = next(i for i, line in enumerate(lines) if line.endswith("failed"))
    return {line.split()[0]: line.split() for line in lines[2:end] if line and ":" not in line.split()[0]}


def test_passing_manifest(tmp_path, capsys):
    path = tmp_path / "ok.toml"
    path.write_text(PASSING)
    assert cli(path) == 0
    out = capsys.readouterr().out
    table = rows(out)
    assert table["robot-grid"][-1] == "pass" and table["zero-lower-bound"][-1] == "pass"
    assert out.splitlines()[-1] == "2 cases: 2 passed, 0 failed"


def test_drifted_value_fails(tmp_path, capsys):
    path = tmp_path / "drift.toml"
    path.write_text(PASSING.replace("lower = 0.3\n", "lower = 0.31\n"))
    assert cli(path, "--json") == 1
    data = json.loads(capsys.readouterr().out)
    by = {c["name"]: c for c in data["cases"]}
    assert by["robot-grid"]["status"] == "pass"
    bad = by["zero-lower-bound"]
    assert bad["status"] == "drift" and bad["diff"] == pytest.approx(0.01) and "lower 0.3 outside expected 0.31" in bad["message"]
    # the zero lower bound makes the cross-check step-bounded, as in `check --engine both`
    assert bad["comparison"] == "bounded k=100" and bad["max_abs_diff"] <= 1e-6
    assert (data["passed"], data["failed"]) == (1, 1)


def test_native_storm_disagreement_from_perturbed_model(tmp_path, capsys):
    path = tmp_path / "slow.toml"
    path.write_text(f'[[case]]\nname = "slow-mixing"\nmodel = "{DATA / "slow_mixing.prism"}"\nproperty = \'Pmax=? [F "goal"]\'\n')
    assert cli(path, "--json") == 1
    (case,) = json.loads(capsys.readouterr().out)["cases"]
    # no expected values: the failure is the cross-check alone, relative to the value: the native value is
    # certified, Storm's change threshold stops 1e-4 (relative) short of the slowly mixing pessimistic value
    assert case["status"] == "disagree" and case["comparison"] == "unbounded"
    assert case["max_abs_diff"] > 1e-9 and case["storm_lower"] == pytest.approx(1.05e-5, rel=1e-3)
    assert "differ by" in case["message"]
    # the same file through `check --engine both` exits 1 too: one rule for both commands
    from bmdp_mc.cli import main

    assert main(["check", str(DATA / "slow_mixing.prism"), 'Pmax=? [F "goal"]', "--engine", "both", "--json",
                 "--precision", "1e-9"]) == 1  # regress certifies to 1e-9 (regress.PRECISION)
    assert json.loads(capsys.readouterr().out)["max_abs_diff"] == case["max_abs_diff"]


def test_case_that_cannot_be_checked_is_an_error(tmp_path, capsys):
    bad = tmp_path / "bad.prism"
    bad.write_text("mdp\nmodule m\n s : [0..1] init 0;\n [a] s=0 -> [0.6,0.7]:(s'=1) + [0.6,0.7]:(s'=0);\n [b] s=1 -> 1:true;\nendmodule\n")
    path = tmp_path / "m.toml"
    path.write_text(PASSING + '\n[[case]]\nname = "invalid"\nmodel = "bad.prism"\nproperty = \'Pmax=? [F "goal"]\'\n')
    assert cli(path) == 1
    out = capsys.readouterr().out
    assert rows(out)["invalid"][-1] == "ERROR" and rows(out)["robot-grid"][-1] == "pass"
    assert "invalid: error: " in out and "lower bounds sum to 1.2 > 1" in out


def test_malformed_manifest_exits_2_naming_case_and_field(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(PASSING.replace("lower = 0.3\n", "lower = 0.3\ntolerance = -1e-6\n"))
    assert cli(path) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "case 'zero-lower-bound': field 'tolerance'" in err
    with pytest.raises(SystemExit) as info:
        cli(path, "--jobs", "0")
    assert info.value.code == 2 and "--jobs: must be at least 1, got 0" in capsys.readouterr().err


def test_update_round_trip(tmp_path, capsys):
    path = tmp_path / "up.toml"
    original = PASSING.replace("lower = 0.3\nupper = 1.0\n", "# no values yet\n").replace(f"upper = {17 / 18!r}", "upper = 0.9")
    path.write_text(original)
    assert cli(path) == 1  # robot-grid drifted (0.9 expected), zero-lower-bound has nothing to compare
    capsys.readouterr()
    assert cli(path, "--update") == 0
    assert "updated" in capsys.readouterr().out
    text = path.read_text()
    assert "# two bundled examples, cross-checked with Storm" in text and "# no values yet" in text
    assert "# 0.7 / 0.9, see the model's comment" in text
    cases = tomllib.loads(text)["case"]
    assert [c["name"] for c in cases] == ["robot-grid", "zero-lower-bound"]
    assert cases[0]["upper"] == pytest.approx(17 / 18, abs=1e-9) and (cases[1]["lower"], cases[1]["upper"]) == (0.3, 1.0)
    assert cli(path) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "2 cases: 2 passed, 0 failed"


def test_junit_file_parses_and_counts_failures(tmp_path, capsys):
    path = tmp_path / "suite.toml"
    path.write_text(PASSING.replace("lower = 0.3\n", "lower = 0.25\n"))
    junit = tmp_path / "out.xml"
    assert cli(path, "--junit", junit) == 1
    suite = ET.parse(junit).getroot().find("testsuite")
    assert (suite.get("name"), suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("suite", "2", "1", "0")
    failed = [tc.get("name") for tc in suite.iter("testcase") if tc.find("failure") is not None]
    assert failed == ["zero-lower-bound"]


def test_project_manifest_passes(capsys):
    """models/regress/core.toml: the bundled examples and the warehouse phiG / phiS products."""
    assert cli(ROOT / "models" / "regress" / "core.toml", "--json") == 0
    data = json.loads(capsys.readouterr().out)
    by = {c["name"]: c for c in data["cases"]}
    assert {"warehouse-phiG", "warehouse-phiS", "zero-lower-bound-drn", "robot-grid-reach"} <= set(by)
    assert all(c["status"] == "pass" and c["engines"] == ["native", "storm"] for c in data["cases"])
    assert all(c["expected"]["lower"] is not None and c["expected"]["upper"] is not None for c in data["cases"])
    assert len(data["abstractions"]) == 1  # phiG and phiS share one abstraction of the warehouse
    assert by["zero-lower-bound-drn"]["comparison"] == "bounded k=100"


def test_workspace_abstraction_file_and_jobs(tmp_path, capsys):
    """A workspace is built once for its cases; its saved file as a case gives the same values; --jobs 2
    gives the same results in the same order as --jobs 1."""
    from bmdp_mc import abstraction

    workspace = ROOT / "models" / "workspaces" / "corridor.json"
    abstraction.build(workspace, density=40, triangles=40, jobs=1).save(tmp_path / "corridor.npz")
    text = PASSING + "".join(
        f'\n[[case]]\nname = "{name}"\n{source}\nspec = "F goal"\nengines = ["native"]\n'
        for name, source in [
            ("built", f'workspace = "{workspace}"\ndensity = 40\ntriangles = 40'),
            ("built-again", f'workspace = "{workspace}"\ndensity = 40\ntriangles = 40'),
            ("from-file", 'abstraction = "corridor.npz"'),
        ]
    ) + f'\n[[case]]\nname = "slow"\nmodel = "{DATA / "slow_mixing.prism"}"\nproperty = \'Pmax=? [F "goal"]\'\n'
    path = tmp_path / "ws.toml"
    path.write_text(text)
    runs = []
    for jobs in ("1", "2"):
        assert cli(path, "--json", "--jobs", jobs) == 1  # the slow-mixing case disagrees
        data = json.loads(capsys.readouterr().out)
        assert len(data["abstractions"]) == 1
        runs.append([{k: v for k, v in c.items() if k != "seconds"} for c in data["cases"]])
    assert runs[0] == runs[1]
    names = ["robot-grid", "zero-lower-bound", "built", "built-again", "from-file", "slow"]
    assert [c["name"] for c in runs[0]] == names
    assert [c["status"] for c in runs[0]] == ["pass"] * 5 + ["disagree"]
    built, again, from_file = (runs[0][i] for i in (2, 3, 4))
    assert 0 < built["lower"] <= built["upper"] <= 1 + 1e-9
    assert (built["lower"], built["upper"]) == (again["lower"], again["upper"]) == (from_file["lower"], from_file["upper"])
