"""``bmdp_mc.check`` and ``bmdp-mc check`` on the bundled examples: values, loading, CLI and errors."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bmdp_mc
from bmdp_mc import IMDP, cli
from bmdp_mc.checking import check_model, load_model
from bmdp_mc.errors import ModelLoadError, PropertyError
from bmdp_mc.io.stormpy_models import from_storm
from bmdp_mc.solvers import storm
from bmdp_mc.solvers.storm import StormUnsupportedError

EXAMPLES = Path(__file__).resolve().parent.parent / "models" / "examples"
ZERO_PRISM = EXAMPLES / "zero_lower_bound.prism"
ZERO_DRN = EXAMPLES / "zero_lower_bound.drn"
GRID = EXAMPLES / "robot_grid.prism"


# ---------------------------------------------------------------------- values on the bundled examples
@pytest.mark.parametrize("path", [ZERO_PRISM, ZERO_DRN])
def test_zero_lower_bound_example(path):
    result = bmdp_mc.check(path, 'Pmax=? [F "goal"]', engine="both")
    assert result.lower == pytest.approx(0.3, abs=1e-12)  # b; a never reaches goal if nature puts 0 on it
    assert result.upper == pytest.approx(1.0, abs=1e-12)
    assert result.comparison == "bounded k=100"
    assert result.storm_lower == pytest.approx(0.3, abs=1e-12)
    assert result.storm_upper == pytest.approx(1 - 0.4**100, abs=1e-12)
    assert result.max_abs_diff <= 1e-6 and result.agrees
    assert result.lower_policy[0] == 1 and result.upper_policy[0] == 0  # b when pessimistic, a when optimistic
    assert (result.states, result.choices, result.transitions) == (3, 4, 6)
    assert set(result.seconds) == {"load", "solve", "storm", "solve_compared", "total"}  # F<=100 solved natively too


def test_zero_example_pmin_and_bounded():
    # Pmin: a gives 0 if nature avoids goal, b gives at most 0.5 when nature pushes toward goal.
    result = bmdp_mc.check(ZERO_PRISM, 'Pmin=? [F "goal"]')
    assert (result.lower, result.upper) == pytest.approx((0.0, 0.5), abs=1e-12)
    # F<=6 with nature helping: a reaches goal with 0.6 per step, 1 - 0.4^6.
    result = bmdp_mc.check(ZERO_PRISM, 'Pmax=? [F<=6 "goal"]', engine="storm")
    assert (result.lower, result.upper) == pytest.approx((0.3, 1 - 0.4**6), abs=1e-12)
    assert result.lower_policy is None and set(result.seconds) == {"load", "storm", "total"}


def test_robot_grid_is_compared_unbounded():
    # One windy move is unavoidable: intended p, lava q, stay otherwise; success p / (p + q).
    result = bmdp_mc.check(GRID, 'Pmax=? ["safe" U "goal"]', engine="both", precision=1e-10)
    assert result.lower == pytest.approx(0.7 / 0.9, abs=1e-8)
    assert result.upper == pytest.approx(0.85 / 0.9, abs=1e-8)
    assert result.comparison == "unbounded" and result.agrees
    assert result.converged is True


def test_ltl_path_formulas_go_through_the_product():
    # trap is absorbing, so avoiding it until goal is just reaching goal, through the product or not
    result = bmdp_mc.check(ZERO_PRISM, 'Pmax=? [(!"trap" U "goal") & F "goal"]', engine="both")
    assert result.property.kind == "ltl" and result.product is not None
    assert (result.lower, result.upper) == pytest.approx((0.3, 1.0), abs=1e-12)
    assert result.comparison == "bounded k=100" and result.agrees
    plain = bmdp_mc.check(ZERO_PRISM, 'Pmax=? [!"trap" U "goal"]', engine="both")
    assert plain.property.kind == "reach" and plain.product is None
    assert (plain.lower, plain.upper) == pytest.approx((0.3, 1.0), abs=1e-12)
    with pytest.raises(PropertyError, match="nope"):
        bmdp_mc.check(ZERO_PRISM, 'Pmax=? [!"nope" U "goal"]')


def test_check_accepts_a_model_in_memory_and_storm_engine():
    model = load_model(GRID)
    native = bmdp_mc.check(model, 'Pmin=? [F<=8 "goal"]')
    by_storm = check_model(model, 'Pmin=? [F<=8 "goal"]', engine="storm")
    assert native.seconds["load"] == 0.0
    assert np.allclose(native.lower_values, by_storm.lower_values, atol=1e-9)
    assert np.allclose(native.upper_values, by_storm.upper_values, atol=1e-9)
    assert np.all(native.lower_values <= native.upper_values + 1e-12)


# ---------------------------------------------------------------------- loading
def test_prism_and_drn_give_the_same_model():
    prism, drn = load_model(ZERO_PRISM), load_model(ZERO_DRN)
    assert np.array_equal(prism.choice_offsets, drn.choice_offsets)
    assert np.array_equal(prism.branch_offsets, drn.branch_offsets)
    assert np.array_equal(prism.successors, drn.successors)
    # Storm's PRISM builder stores the bound 0.4 as 0.39999999999999997.
    assert np.allclose(prism.lower, drn.lower, rtol=0, atol=1e-15)
    assert np.allclose(prism.upper, drn.upper, rtol=0, atol=1e-15)
    assert prism.action_names == drn.action_names == ("a", "b", "stay")
    assert np.array_equal(prism.choice_actions, drn.choice_actions)
    assert prism.initial == drn.initial == 0
    # PRISM has the built-in (here empty) label "deadlock", DRN has no such notion.
    assert not prism.labels["deadlock"].any()
    assert {k: v.tolist() for k, v in prism.labels.items() if k != "deadlock"} == {
        k: v.tolist() for k, v in drn.labels.items()
    }
    assert prism.state_values["s"].tolist() == [0, 1, 2]


def test_umb_written_by_storm_loads_back(tmp_path):
    sp = storm.import_stormpy()
    path = tmp_path / "zero.umb"
    sp.io.export_to_umb(storm.to_storm(load_model(ZERO_DRN)), path)
    back, original = load_model(path), load_model(ZERO_DRN)
    assert back.to_dict() == original.to_dict()
    assert back.labels.keys() == original.labels.keys()


@pytest.mark.parametrize(
    "name, module, writer, prop",
    [
        ("grid.umb", "bmdp_mc.io.umb", "write_umb", 'Pmax=? ["safe" U "goal"]'),
        ("grid.tra", "bmdp_mc.io.explicit", "write_explicit", 'Pmax=? ["safe" U "goal"]'),
        ("grid.bmdp", "bmdp_mc.io.bmdp_tool", "write_bmdp_tool", 'Pmax=? [F "goal"]'),  # only the goal label
    ],
)
def test_formats_written_by_bmdp_mc_check_alike(tmp_path, name, module, writer, prop):
    write = getattr(pytest.importorskip(module), writer)
    model = load_model(GRID)
    write(model, tmp_path / name)
    again = bmdp_mc.check(tmp_path / name, prop)
    assert again.states == model.num_states and again.transitions == model.num_transitions
    original = bmdp_mc.check(model, prop)
    assert (again.lower, again.upper) == pytest.approx((original.lower, original.upper), abs=1e-12)


def test_float_storm_models_become_point_intervals(tmp_path):
    sp = storm.import_stormpy()
    path = tmp_path / "plain.prism"
    path.write_text("mdp\nmodule m\n s : [0..1] init 0;\n [go] s=0 -> 0.25:(s'=0) + 0.75:(s'=1);\n [] s=1 -> true;\nendmodule\n")
    options = sp.BuilderOptions()
    options.set_build_all_labels()
    options.set_build_choice_labels()
    model = from_storm(sp.build_model(sp.parse_prism_program(str(path)), options=options))  # float values
    assert model.to_dict() == {0: {"go": {0: (0.25, 0.25), 1: (0.75, 0.75)}}, 1: {"c0": {1: (1.0, 1.0)}}}
    assert model.is_point and load_model(path).to_dict() == model.to_dict()


def test_unlabelled_choices_variables_and_dtmcs(tmp_path):
    path = tmp_path / "m.pm"
    path.write_text(
        "mdp\nmodule m\n x : [0..2] init 1;\n b : bool init false;\n"
        " [] x<2 -> 0.5:(x'=x+1) + 0.5:(b'=!b);\n [go] x<2 -> 1:(x'=2);\n [] x<2 -> 1:(x'=0);\n"
        " [] x=2 -> 1:true;\nendmodule\n"
    )
    model = load_model(path)
    # unlabelled choices are named by their local index within the state
    assert model.choice_names(model.initial) == ["c0", "go", "c2"]
    assert model.lower[: model.branch_offsets[1]].tolist() == [0.5, 0.5]  # plain p -> [p, p]
    assert {int(x) for x in model.state_values["x"]} == {0, 1, 2} and set(model.state_values["b"]) <= {0, 1}
    dtmc = tmp_path / "d.pm"
    dtmc.write_text("dtmc\nmodule m\n x : [0..1] init 0;\n [] x=0 -> [0.2,0.6]:(x'=1) + [0.4,0.8]:true;\n [] x=1 -> true;\nendmodule\n")
    chain = load_model(dtmc)
    assert chain.num_choices == chain.num_states == 2 and chain.choice_names(0) == ["c0"]


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("m.prism", "mdp\nmodule m\n s : [0..1] init 0;\n [a] s=0 -> [0,0.6]:(s=1);\nendmodule\n", r"m\.prism: Parsing error at 4:"),
        ("m.prism", "mdp\nconst double p;\nmodule m\n s : [0..1] init 0;\n [] true -> p:(s'=1) + 1-p:(s'=0);\nendmodule\n", "undefined constant p: give it with --const p="),
        ("m.prism", "mdp\nmodule m\n s : [0..1];\n [] true -> 1:(s'=1-s);\nendmodule\ninit true endinit\n", "2 initial states"),
        ("m.prism", "mdp\nmodule m\n s : [0..1] init 0;\n [a] s=0 -> [0.7,0.8]:(s'=1) + [0.5,0.6]:(s'=0);\n [] s=1 -> true;\nendmodule\n", "state 0, action 'a'.*lower bounds sum to 1.2"),
        ("m.drn", "@type: MDP\n@model\nstate 0\n", r"m\.drn: "),
        ("m.umb", "not an archive", r"m\.umb: "),
        ("m.txt", "", "unsupported format '.txt'; supported extensions: .*.drn, .*.prism"),
        ("m", "", r"unsupported format '\(no extension\)'"),
    ],
)
def test_bad_model_files_are_one_line_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ModelLoadError, match=message) as info:
        load_model(path)
    assert "\n" not in str(info.value)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ModelLoadError, match="nowhere.prism: no such file"):
        bmdp_mc.check("nowhere.prism", 'Pmax=? [F "goal"]')
    (tmp_path / "folder.prism").mkdir()
    with pytest.raises(ModelLoadError, match="folder.prism: not a file"):
        load_model(tmp_path / "folder.prism")


def test_bad_queries():
    with pytest.raises(PropertyError, match="model has no label 'nope'; its labels are: deadlock, goal, init, trap"):
        bmdp_mc.check(ZERO_PRISM, 'Pmax=? [F "nope"]')
    with pytest.raises(PropertyError, match="unknown variable or undefined constant 'goal'; the model's variables are: s"):
        bmdp_mc.check(ZERO_PRISM, "Pmax=? [F goal]")
    with pytest.raises(StormUnsupportedError, match="not graph-preserving"):
        bmdp_mc.check(ZERO_PRISM, 'Pmax=? [F "goal"]', engine="storm")
    with pytest.raises(bmdp_mc.BmdpError, match="unknown engine 'fast'"):
        bmdp_mc.check(ZERO_PRISM, 'Pmax=? [F "goal"]', engine="fast")


# ---------------------------------------------------------------------- CLI
def run_cli(capsys, *argv):
    status = cli.main(["check", *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_json_both(capsys):
    status, out, err = run_cli(capsys, ZERO_PRISM, 'Pmax=? [F "goal"]', "--engine", "both", "--json")
    assert status == 0 and err == ""
    data = json.loads(out)
    assert data["lower"] == pytest.approx(0.3) and data["upper"] == pytest.approx(1.0)
    assert (data["states"], data["choices"], data["transitions"]) == (3, 4, 6)
    assert data["comparison"] == "bounded k=100" and data["max_abs_diff"] <= 1e-6
    assert data["storm_lower"] == pytest.approx(0.3) and set(data["seconds"]) >= {"load", "solve", "storm", "total"}


def test_cli_text(capsys):
    status, out, _ = run_cli(capsys, GRID, 'Pmax=? [F<=10 "goal"]', "--engine", "both")
    assert status == 0
    assert "lower " in out and "upper " in out and "storm      bounded k=10" in out and "agree" in out


def test_cli_exit_1_when_storm_disagrees(capsys, monkeypatch):
    real = storm.solve_natures

    def perturbed(*args, **kwargs):
        low, high = real(*args, **kwargs)
        return dataclasses.replace(low, values=low.values + 1e-4), high

    monkeypatch.setattr(storm, "solve_natures", perturbed)
    status, out, _ = run_cli(capsys, GRID, 'Pmax=? [F "goal"]', "--engine", "both", "--json", "--precision", "1e-10")
    data = json.loads(out)
    assert status == 1 and data["max_abs_diff"] == pytest.approx(1e-4, rel=1e-3) and data["agrees"] is False
    status, out, _ = run_cli(capsys, GRID, 'Pmax=? [F "goal"]', "--engine", "both")
    assert status == 1 and "DISAGREE" in out


@pytest.mark.parametrize(
    "model, prop, message",
    [
        ("nowhere.prism", 'Pmax=? [F "goal"]', "nowhere.prism: no such file"),
        (ZERO_PRISM, 'Pmax=? [F "nope"]', "model has no label 'nope'"),
        (ZERO_PRISM, "Pmax [F goal]", "cannot parse property"),
        (EXAMPLES / "zero_lower_bound.txt", 'Pmax=? [F "goal"]', "unsupported format '.txt'"),
        (ZERO_PRISM, 'Pmax=? [F "goal"]', "not graph-preserving"),  # with --engine storm below
    ],
)
def test_cli_bad_input_exit_2(capsys, model, prop, message):
    engine = "storm" if message == "not graph-preserving" else "native"
    status, out, err = run_cli(capsys, model, prop, "--engine", engine)
    assert status == 2 and out == ""
    assert err.startswith("bmdp-mc check: error: ") and message in err and err.count("\n") == 1


def test_cli_process_output_is_clean(tmp_path):
    """Storm logs to the process's stdout, below Python: --json must still print only the JSON object."""
    repo = Path(__file__).resolve().parent.parent
    command = [sys.executable, "-m", "bmdp_mc.cli", "check"]
    done = subprocess.run([*command, str(ZERO_PRISM), 'Pmax=? [F "goal"]', "--engine", "both", "--json"],
                          cwd=repo, capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == ""
    assert json.loads(done.stdout)["lower"] == pytest.approx(0.3)
    bad = tmp_path / "bad.prism"
    bad.write_text("mdp\nmodule m\n s : [0..1] init 0;\n [a] s=0 -> [0,0.6]:(s=1);\nendmodule\n")
    done = subprocess.run([*command, str(bad), 'Pmax=? [F "goal"]'], cwd=repo, capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "bad.prism: Parsing error at 4:" in done.stderr


def test_cli_usage_error_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["check", str(ZERO_PRISM), 'Pmax=? [F "goal"]', "--engine", "fast"])
    assert info.value.code == 2
    assert "invalid choice: 'fast'" in capsys.readouterr().err


def test_result_is_independent_of_path_type():
    model = IMDP.from_dict({0: {"go": {1: (0.2, 0.9), 0: (0.1, 0.8)}}, 1: {"stay": {1: 1.0}}}, labels={"goal": [1]})
    result = bmdp_mc.check(model, 'Pmin=? [F "goal"]', engine="both")
    assert (result.lower, result.upper) == pytest.approx((1.0, 1.0), abs=1e-9)
    assert result.comparison == "unbounded"
