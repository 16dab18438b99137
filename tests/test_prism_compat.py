"""PRISM compatibility of check: constants, properties files, state-formula targets, interval spellings,
interval DTMCs, and the CLI end to end (values worked out by hand in the comments)."""

import json
from pathlib import Path

import numpy as np
import pytest

import bmdp_mc
from bmdp_mc import cli
from bmdp_mc.checking import check_file, load_model
from bmdp_mc.commands.check import parse_constants
from bmdp_mc.errors import ModelLoadError, NotCoSafeError, PropertyError
from bmdp_mc.imdp import IMDP
from bmdp_mc.properties import parse_property
from bmdp_mc.props_file import parse_props
from bmdp_mc.state_formula import parse_state_formula

EXAMPLES = Path(__file__).resolve().parents[1] / "models" / "examples"
ROBOT = EXAMPLES / "interval_robot.prism"
ROBOT_PROPS = EXAMPLES / "interval_robot.props"
CHAIN = EXAMPLES / "interval_chain.prism"
EPS = {"eps": 0.1}


def run_cli(capsys, *argv):
    status = cli.main(["check", *map(str, argv)])
    out, err = capsys.readouterr()
    return status, out, err


# ---------------------------------------------------------------------- state formulas
def _toy() -> IMDP:
    return IMDP.from_dict(
        {s: {"a": {(s + 1) % 5: 1.0}} for s in range(5)},
        labels={"a": [0, 1, 2], "b": [2, 3]},
        state_values={"s": np.arange(5), "x": np.array([0, 5, 1, 4, 2])},
    )


@pytest.mark.parametrize(
    "text, states",
    [
        ("s=2 | s=4", [2, 4]),
        ('"a" & !"b"', [0, 1]),
        ("x<3", [0, 2, 4]),
        ("true", [0, 1, 2, 3, 4]),
        ("false", []),
        ("s>=N-2 & x!=4", [2, 4]),
        ("(s=1 => x=5) & s<=1", [0, 1]),
        ("x-s*1 = 4", [1]),
        ('"b" <=> s=3', [0, 1, 3, 4]),
        ("s/2 = 1", [2]),
        ("(s<2 ? x : s) = 3", [3]),
        ("min(s=4 ? x : N+1, s) < 2", [0, 1]),
        ("max(s, x, 3) = 4", [3, 4]),
        ("func(max, s, 1) = 1", [0, 1]),
        ("floor(x/2) = 2 | ceil(s/3) = 2", [1, 3, 4]),
        ("pow(2, s) = 8 | mod(x, 4) = 1", [1, 2, 3]),
        ("round(x/4) = 1 & log(pow(2, s), 2) >= 2", [3, 4]),
    ],
)
def test_state_formulas_on_states(text, states):
    mask = parse_state_formula(text).states(_toy(), {"N": 4})
    assert np.flatnonzero(mask).tolist() == states


def test_state_formula_errors_name_the_culprit():
    model = _toy()
    with pytest.raises(PropertyError, match="unknown variable or undefined constant 'y'; the model's variables are: s, x"):
        parse_state_formula("y<3").states(model)
    with pytest.raises(PropertyError, match="no label 'c'; its labels are: a, b"):
        parse_state_formula('"c"').states(model)
    with pytest.raises(PropertyError, match="not a Boolean expression"):
        parse_state_formula("s+1").states(model)
    with pytest.raises(PropertyError, match="unexpected character '#'"):
        parse_state_formula("s # 2")
    assert parse_state_formula('"a" & x<3').labels == ("a",)
    assert parse_state_formula("s=N | x>K").identifiers == ("s", "N", "x", "K")


def test_targets_and_constraints_are_state_formulas():
    model = _toy()  # a cycle 0 -> 1 -> ... -> 4 -> 0
    result = bmdp_mc.check(model, "Pmax=? [F<=2 s=2 | s=4]")
    assert result.lower_values.tolist() == [1, 1, 1, 1, 1]  # within 2 steps of 2 or 4 from everywhere
    result = bmdp_mc.check(model, "Pmax=? [F<=1 x=4]")
    assert result.lower_values.tolist() == [0, 0, 1, 1, 0]
    result = bmdp_mc.check(model, 'Pmax=? [!"b" U s=4]')  # blocked by 2, 3
    assert result.lower_values.tolist() == [0, 0, 0, 0, 1]
    with pytest.raises(PropertyError, match="unknown variable or undefined constant 'z'"):
        bmdp_mc.check(model, "Pmax=? [F z=1]")


def test_loader_fills_state_values_and_rewards():
    model = load_model(ROBOT, EPS)
    assert sorted(model.state_values["s"].tolist()) == list(range(6))  # Storm numbers states its own way
    assert set(model.rewards) == {"steps", "fuel"}
    assert model.rewards["steps"].state.tolist() == [1.0] * 6
    fuel = model.rewards["fuel"].action  # jump 2, go 1, others 0
    names = [model.action_of(c) for c in range(model.num_choices)]
    assert fuel.tolist() == [{"jump": 2.0, "go": 1.0}.get(a, 0.0) for a in names]
    # eps enters the intervals of s1's jump: [0.4, 0.6] twice
    s1 = int(np.flatnonzero(model.state_values["s"] == 1)[0])
    jump = model.choice_offsets[s1] + model.choice_names(s1).index("jump")
    b0, b1 = model.branch_offsets[jump], model.branch_offsets[jump + 1]
    assert np.allclose(model.lower[b0:b1], 0.4) and np.allclose(model.upper[b0:b1], 0.6)


# ---------------------------------------------------------------------- constants
def test_constants_in_model_and_property():
    # model constant N = 5 (target s=N), property constant k; eps undefined in the model
    result = bmdp_mc.check(ROBOT, 'Pmax=? [!"hazard" U<=k s=N]', constants={**EPS, "k": 2})
    # two steps avoiding s1: s0 -jump-> s4 (0.2) -go-> s5
    assert (result.lower, result.upper) == (pytest.approx(0.2), pytest.approx(0.2))
    wider = bmdp_mc.check(ROBOT, 'Pmaxmin=? [F "target"]', constants={"eps": 0.2})
    assert wider.value == pytest.approx(0.3)  # s1 jump reaches s4 with 0.5 - eps


def test_constant_errors():
    with pytest.raises(ModelLoadError, match="undefined constant eps: give it with --const eps="):
        bmdp_mc.check(ROBOT, 'Pmax=? [F "target"]')
    with pytest.raises(PropertyError, match="undefined constant 'k'"):
        bmdp_mc.check(ROBOT, 'Pmax=? [F<=k "target"]', constants=EPS)
    with pytest.raises(PropertyError, match="constant 'epsilon' is not used by the model or the properties"):
        bmdp_mc.check(ROBOT, 'Pmax=? [F "target"]', constants={**EPS, "epsilon": 1})
    with pytest.raises(PropertyError, match="step bound must be an integer"):
        bmdp_mc.check(ROBOT, 'Pmax=? [F<=k "target"]', constants={**EPS, "k": 1.5})


def test_parse_constants_follows_prisms_syntax():
    assert parse_constants("delta=0.05,K=2, b=true ,x=-1e-3") == {"delta": 0.05, "K": 2, "b": True, "x": -1e-3}
    assert parse_constants("") == {}
    for bad in ("delta", "=3", "d=", "d=abc", "2x=1"):
        with pytest.raises(PropertyError, match="bad"):
            parse_constants(bad)


# ---------------------------------------------------------------------- interval spellings and IDTMCs
@pytest.mark.parametrize(
    "prop, value",
    [
        # s0 takes go to s1, whose jump reaches s4 (then s5) with [0.4, 0.6]; jump at s0 gives 0.2 + 0.2 * 0.4
        ('Pmaxmin=? [F "target"]', 0.4),
        ('Pmaxmax=? [F "target"]', 0.6),
        ('Pminmin=? [F "target"]', 0.0),
        ('Pminmax=? [F "target"|"home"]', 1.0),
        ('R{"steps"}minmin=? [F "target" | "home"]', 1.2 + 0.2 * 1.25),
    ],
)
def test_prism_interval_spellings(prop, value):
    result = bmdp_mc.check(ROBOT, prop, constants=EPS, engine="both", precision=1e-10)
    assert result.value == pytest.approx(value, abs=1e-8)
    spelled = parse_property(prop)
    assert result.value == (result.lower if spelled.nature == "min" else result.upper)
    assert result.agrees


def test_spellings_are_the_resolutions_of_pmax_and_pmin():
    both = bmdp_mc.check(ROBOT, 'Pmax=? [F "target"]', constants=EPS)
    assert both.value is None and (both.lower, both.upper) == (pytest.approx(0.4), pytest.approx(0.6))
    assert bmdp_mc.check(ROBOT, 'Pmaxmin=? [F "target"]', constants=EPS).value == both.lower
    assert bmdp_mc.check(ROBOT, 'Pmaxmax=? [F "target"]', constants=EPS).value == both.upper
    low = bmdp_mc.check(ROBOT, 'Pmin=? [F "home"]', constants=EPS)
    assert bmdp_mc.check(ROBOT, 'Pminmin=? [F "home"]', constants=EPS).value == low.lower
    assert bmdp_mc.check(ROBOT, 'Pminmax=? [F "home"]', constants=EPS).value == low.upper


def test_interval_dtmc_pmax_pmin_are_natures():
    # F "done": nature max v1 = 0.3 v0 + 0.5, v0 = 0.6 v1 + 0.4 * 0.7 -> v0 = 29/41;
    #           nature min v1 = 0.3 v0 + 0.3, v0 = 0.6 v1 + 0.4 * 0.5 -> v0 = 19/41
    assert bmdp_mc.check(CHAIN, 'Pmax=? [F "done"]', precision=1e-11).value == pytest.approx(29 / 41, abs=1e-9)
    assert bmdp_mc.check(CHAIN, 'Pmin=? [F s=3]', precision=1e-11).value == pytest.approx(19 / 41, abs=1e-9)
    bare = bmdp_mc.check(CHAIN, 'P=? [F "done"]', engine="both")
    assert bare.value is None and (bare.lower, bare.upper) == (pytest.approx(19 / 41), pytest.approx(29 / 41))
    assert bare.agrees
    # two steps: 0.6 * 0.7 + 0.4 * 0.5 and 0.6 * 0.3 + 0.4 * 0.5
    bounded = bmdp_mc.check(CHAIN, 'Pmax=? [F<=2 "done"]')
    assert (bounded.lower, bounded.upper, bounded.value) == pytest.approx((0.38, 0.62, 0.62))
    reward = bmdp_mc.check(CHAIN, 'Rmax=? [F s>=3]', engine="both")
    assert reward.value == reward.upper and reward.agrees and np.isfinite(reward.value)
    assert bmdp_mc.check(CHAIN, 'Rmin=? [F "done"]').value == np.inf  # fail is reached with positive probability


def test_bare_p_needs_no_nondeterminism():
    with pytest.raises(PropertyError, match="P=\\? needs Pmax or Pmin on a model with nondeterminism"):
        bmdp_mc.check(ROBOT, 'P=? [F "target"]', constants=EPS)
    point = IMDP.from_dict({0: {"a": {0: 0.5, 1: 0.5}}, 1: {"a": {1: 1.0}}}, labels={"g": [1]})
    assert bmdp_mc.check(point, 'P=? [F<=1 "g"]').value == 0.5


# ---------------------------------------------------------------------- properties files
EXPECTED = {  # the values of interval_robot.props with eps = 0.1, worked out by hand
    "reach_pess": 0.4,
    "reach_opt": 0.6,
    "reach": None,
    "home_bounded": 0.76,  # jump: 0.6 to s3 now, 0.2 to s4 then go, up: 0.8
    "time_best": 1.2 + 0.2 * 1.25,
    "time_worst": 1.4 + 0.2 / 0.7,
    "fuel": np.inf,
    "steps_k": 3.0,
}


def test_props_file_through_the_api():
    results = check_file(ROBOT, ROBOT_PROPS, constants=EPS, engine="both", precision=1e-10)
    assert [r.name for r in results] == list(EXPECTED)
    for r in results:
        expected = EXPECTED[r.name]
        assert (r.value is None) if expected is None else (r.value == pytest.approx(expected, abs=1e-8)), r.name
        assert r.agrees, r.name
    assert results[3].property.text == 'Pmax=? [ "safe" U<=k s=2 | s=3 ]'  # spans two lines in the file


def test_props_file_cli_json_and_text(capsys):
    status, out, err = run_cli(capsys, ROBOT, ROBOT_PROPS, "--const", "eps=0.1", "--json")
    assert status == 0 and err == ""
    rows = json.loads(out)
    assert [row["name"] for row in rows] == list(EXPECTED)
    assert rows[6]["value"] == rows[6]["lower"] == "inf"
    assert rows[0]["value"] == pytest.approx(0.4) and rows[0]["model"] == str(ROBOT)
    status, out, _ = run_cli(capsys, ROBOT, ROBOT_PROPS, "--const", "eps=0.1", "--engine", "both")
    lines = out.splitlines()
    assert status == 0 and len(lines) == 2 + len(EXPECTED)
    assert lines[2].split()[:2] == ["reach_pess", "Pmaxmin=?"] and "unbounded: agree" in lines[2]


def test_single_property_json_keeps_its_object(capsys):
    status, out, _ = run_cli(capsys, ROBOT, 'Pmaxmin=? [F "target"]', "--const", "eps=0.1", "--json")
    row = json.loads(out)
    assert status == 0 and isinstance(row, dict) and "name" not in row
    assert {"lower", "upper", "states", "choices", "transitions", "seconds", "value"} <= set(row)


def test_props_file_items():
    parsed = parse_props(
        '// header\nconst int k = 2*N;\nconst double p;\nconst bool b = true;\nlabel "far" = s>k; // tail\n'
        'P=? [F "far"]\n"named": Pmin=? [ F<=k\n   "far" ];\nR{"r"}max=? [C<=k]',
        {"N": 2, "p": 0.5},
    )
    assert parsed.constants == {"k": 4, "p": 0.5, "b": True}
    assert list(parsed.labels) == ["far"] and parsed.labels["far"].text == "s>k"
    assert [(p.name, p.kind, p.steps) for p in parsed.properties] == [(None, "reach", None), ("named", "reach", 4), (None, "cumulative", 4)]


@pytest.mark.parametrize(
    "text, message",
    [
        ('Pmax=? [F "a"]\nfoo bar\n', "^props:2:1: expected a query .*, found 'foo'$"),
        ('P=? [F "a"]\n  P=? [F $]', "^props:2:10: unexpected character, found '\\$'$"),
        ("const int k;\nPmax=? [F<=k true]", "props:1: undefined constant 'k'"),
        ("const int k = 1.5;\nP=? [F true]", "declared int"),
        ('Pmax=? [F "a"\n', "^props:1: expected '\\[path formula\\]' to close the query, found the end of the file$"),
        ("// nothing\n", "has no query"),
        ('P>=2 [F "a"]', "probability bound must be a number in"),
        ('label "x" = ;\nP=? [F "x"]', "^props:1:13: expected a value, a variable, a label or '\\(', found ';'$"),
    ],
)
def test_bad_props_files(text, message):
    with pytest.raises(PropertyError, match=message):
        parse_props(text, source="props")


def test_props_file_errors_exit_2_with_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.props"
    bad.write_text('Pmax=? [F "target"]\nPmax=? [F "target" ] junk\n')
    status, out, err = run_cli(capsys, ROBOT, bad, "--const", "eps=0.1")
    assert status == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"{bad}:2:" in err
    for argv, message in [
        ((ROBOT, 'Pmax=? [F "target"]'), "undefined constant eps"),
        ((ROBOT, 'Pmax=? [F t=1]', "--const", "eps=0.1"), "unknown variable or undefined constant 't'"),
        ((ROBOT, 'Pmax=? [F "target"]', "--const", "eps"), "bad constant definition 'eps'"),
        ((ROBOT, 'R{"time"}max=? [F "home"]', "--const", "eps=0.1"), "no reward structure 'time'"),
    ]:
        status, out, err = run_cli(capsys, *argv)
        assert status == 2 and out == "" and len(err.strip().splitlines()) == 1 and message in err, err


def test_props_file_checks_every_query_it_can(capsys, tmp_path):
    # as PRISM: a query that parses but cannot be checked is reported with its line, the others are checked
    props = tmp_path / "mixed.props"
    props.write_text('Pmaxmin=? [ F "target" ]\n\n"inf": Pmax=? [ G F "target" ]\nPmax=? [ F "nowhere" ]\n'
                     'Pmaxmax=? [ F "target" ]\n')
    with pytest.raises(NotCoSafeError, match=f"^{props}:3: property 'Pmax=\\? \\[ G F \"target\" \\]': not "
                       "syntactically co-safe: G at column 1 of 'G F \"target\"'") as info:
        check_file(ROBOT, props, constants=EPS)
    assert info.value.operator == "G"
    rows = check_file(ROBOT, props, constants=EPS, keep_going=True)
    assert [type(r).__name__ for r in rows] == ["Result", "Failure", "Failure", "Result"]
    assert [r.line for r in rows[1:3]] == [3, 4] and rows[1].property.name == "inf"
    assert rows[2].message.startswith(f"{props}:4: ") and "nowhere" in rows[2].message
    single, alone = tmp_path / "one.props", []
    for text in ('Pmaxmin=? [ F "target" ]', 'Pmaxmax=? [ F "target" ]'):
        single.write_text(text)
        alone.append(check_file(ROBOT, single, constants=EPS)[0].value)
    assert [rows[0].value, rows[3].value] == alone == [pytest.approx(0.4), pytest.approx(0.6)]

    status, out, err = run_cli(capsys, ROBOT, props, "--const", "eps=0.1")
    assert status == 2 and err.splitlines() == [f"bmdp-mc check: error: {rows[1].message}",
                                                f"bmdp-mc check: error: {rows[2].message}"]
    table = out.splitlines()
    assert len(table) == 2 + 4 and "states" in table[0]
    assert table[3].split()[:2] == ["inf", "Pmax=?"] and "not checked (line 3)" in table[3]
    status, out, err = run_cli(capsys, ROBOT, props, "--const", "eps=0.1", "--json")
    objects = json.loads(out)
    assert status == 2 and len(err.splitlines()) == 2
    assert [o.get("error") for o in objects] == [None, rows[1].message, rows[2].message, None]
    assert objects[1]["line"] == 3 and objects[1]["name"] == "inf" and objects[0]["value"] == pytest.approx(0.4)


def test_a_query_that_is_not_co_safe_names_itself(capsys):
    status, out, err = run_cli(capsys, ROBOT, 'Pmax=? [ F "target" & G "home" ]', "--const", "eps=0.1")
    assert status == 2 and out == ""
    assert err.strip() == ("bmdp-mc check: error: property 'Pmax=? [ F \"target\" & G \"home\" ]': not syntactically "
                           "co-safe: G at column 14 of 'F \"target\" & G \"home\"' (only co-safe LTL is checked)")


def test_props_file_labels_reach_ltl_queries(tmp_path):
    props = tmp_path / "ltl.props"
    props.write_text('label "corridor" = s=4;\nPmax=? [ F ("corridor" & F "target") ]\n')
    (result,) = check_file(ROBOT, props, constants=EPS)
    assert result.product is not None
    # through s4: jump at s0 (0.2) or go then jump at s1 ([0.4, 0.6])
    assert (result.lower, result.upper) == (pytest.approx(0.4), pytest.approx(0.6))


# ---------------------------------------------------------------------- what PRISM reads and Storm does not
def test_model_type_after_constants_and_constants_used_before_declared(tmp_path):
    # PRISM accepts the model type after the constants and a constant defined from a later one
    # (PRISM's own zeroconf_dl_int.prism and csma2_2_int.prism); Storm's parser refuses both.
    path = tmp_path / "late.prism"
    path.write_text(
        "// a comment first\n"
        "const int top = 2*half;   // uses a constant declared below\n"
        "const double p;\n"
        "global g : [0..1] init 0;  // an init before the model type\n"
        'label "one" = g=1;         // the mdp keyword follows\n'
        "mdp\n"
        "const int half = 1;\n"
        "module m\n"
        "  s : [0..top] init 0;\n"
        "  [go] s<top -> [p,p+0.1]:(s'=s+1) + [1-p-0.1,1-p]:(s'=s);\n"
        "  [stay] s=top -> true;\n"
        "endmodule\n"
        "formula near = min(s, top-1) >= half;\n"
        'label "end" = s=top;\n'
    )
    model = load_model(path, {"p": 0.5})
    assert model.num_states == 3
    # the chain reaches s=2 with probability 1 whatever nature does; F<=2: p^2 .. (p+0.1)^2
    result = bmdp_mc.check(path, 'Pmax=? [F<=2 "end"]', constants={"p": 0.5})
    assert (result.lower, result.upper) == (pytest.approx(0.25), pytest.approx(0.36))
    assert bmdp_mc.check(path, "Pmax=? [F<=1 near]", constants={"p": 0.5}).upper == pytest.approx(0.6)


def test_storm_errors_of_files_the_rewrite_cannot_help_are_storms(tmp_path):
    path = tmp_path / "bad.prism"
    path.write_text("const int a = b;\nconst int b = a;\nmdp\nmodule m s : [0..1]; [] true -> (s'=0); endmodule\n")
    with pytest.raises(ModelLoadError, match="bad.prism"):
        load_model(path)


def test_ltl_with_state_formula_atoms(tmp_path):
    # PRISM's dtmc_pctl.prism.cosafe.props asks Pmin=? [ X F s>=2 ]; atoms are state formulas, not only labels
    path = tmp_path / "walk.prism"
    path.write_text(
        "dtmc\n"
        "module m\n"
        "  s : [0..3] init 0;\n"
        "  [] s=0 -> [0.2,0.4]:(s'=1) + [0.6,0.8]:(s'=3);\n"
        "  [] s=1 -> (s'=2);\n"
        "  [] s>=2 -> true;\n"
        "endmodule\n"
        'rewards "steps" true : 1; endrewards\n'
    )
    # X F s=2: the first step must go to 1 (then 2 follows): [0.2, 0.4]
    result = bmdp_mc.check(path, "Pmax=? [ X F s=2 ]")
    assert (result.lower, result.upper) == (pytest.approx(0.2), pytest.approx(0.4))
    # several atoms, one inside X
    both = bmdp_mc.check(path, "Pmax=? [ (s<2) U (s=2 & X s=2) ]")
    assert (both.lower, both.upper) == (pytest.approx(0.2), pytest.approx(0.4))
    # co-safe reward: X F s>=2 holds after 1 step on 0 -> 3 and after 2 on 0 -> 1 -> 2:
    # 1 * P(3) + 2 * P(1), P(1) in [0.2, 0.4]
    reward = bmdp_mc.check(path, 'R{"steps"}max=? [ X F s>=2 ]')
    assert (reward.lower, reward.upper) == (pytest.approx(1.2), pytest.approx(1.4))


def test_drn_with_labels_before_rewards(tmp_path):
    # Storm's idtmc/tiny-03.drn writes "state 0 init [0]" (labels, then the state reward), which Storm's
    # current parser reads and stormpy 2.0's refuses ("Unexpected token '[0]' among labels")
    path = tmp_path / "tiny.drn"
    path.write_text(
        "@type: DTMC\n@value_type: double-interval\n@parameters\n\n@reward_models\ncost\n@nr_states\n4\n"
        "@nr_choices\n4\n@model\n"
        "state 0 init [0]\n\taction 0\n\t\t1 : [0.3, 0.7]\n\t\t2 : [0.3, 0.7]\n"
        "state 1 [5]\n\taction 0\n\t\t3 : [1, 1]\n"
        "state 2 [10]\n\taction 0\n\t\t3 : [1, 1]\n"
        "state 3 target [0]\n\taction 0\n\t\t3 : [1, 1]\n"
    )
    model = load_model(path)
    assert model.labels["target"].tolist() == [False, False, False, True]
    assert model.rewards["cost"].state.tolist() == [0, 5, 10, 0]
    # 5 * P(1) + 10 * P(2): nature sends 0.7 to the cheaper or the dearer successor
    result = bmdp_mc.check(path, 'R=? [F "target"]')
    assert (result.lower, result.upper) == (pytest.approx(6.5), pytest.approx(8.5))


def test_drn_rewrite_touches_only_state_lines_with_trailing_rewards():
    from bmdp_mc.io.stormpy_models import _DRN_LABELS_THEN_REWARDS as pattern

    plain = "state 0 init\n\taction a\n\t\t1 : [0.9, 1]\nstate 1 target\n\taction a\n\t\t1 : [1, 1]\n"
    assert pattern.sub(r"\1 \3\2", plain) == plain
    assert pattern.sub(r"\1 \3\2", "state 4 init goal [1.5, 2]\n") == "state 4 [1.5, 2] init goal\n"


def test_integer_value_of_a_double_constant(tmp_path):
    # PRISM's robot-ltl.prism.args: -const e=0 for "const double e;" (Storm refuses an integer there)
    path = tmp_path / "e.prism"
    path.write_text("dtmc\nconst double e;\nmodule m\n  s : [0..1] init 0;\n"
                    "  [] s=0 -> [0.5-e,0.5+e]:(s'=1) + [0.5-e,0.5+e]:(s'=0);\n  [] s=1 -> true;\nendmodule\n")
    result = bmdp_mc.check(path, "P=? [F<=1 s=1]", constants=parse_constants("e=0"))
    assert (result.lower, result.upper) == (0.5, 0.5)
