"""``bmdp-mc dfa``: table, JSON and dot outputs, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bmdp_mc.cli import main
from bmdp_mc.ltl import to_dfa

PHI_G = "(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9"


def test_table(capsys):
    assert main(["dfa", "(!p9 U (p1|p3)) & F p9"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "formula       (!p9 U (p1 | p3)) & F p9"
    assert out[1] == "propositions  p1 p3 p9"
    assert out[2] == "states        4 (initial 0; accepting 3; rejecting sink 1)"
    assert out[4].split() == ["from", "to", "guard"]
    rows = [line.split(maxsplit=2) for line in out[5:]]
    assert ["0", "2", "!p9 & (p1 | p3)"] in rows
    assert ["3", "3", "true"] in rows
    assert len(rows) == 8


def test_json_fields(capsys):
    assert main(["dfa", PHI_G, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"states", "initial", "accepting", "propositions", "transitions"}
    dfa = to_dfa(PHI_G)
    assert data["states"] == 10 == dfa.num_states
    assert data["initial"] == dfa.initial
    assert data["accepting"] == sorted(dfa.accepting)
    assert data["propositions"] == [f"p{i}" for i in range(1, 10)]
    assert all(set(t) == {"from", "to", "guard"} for t in data["transitions"])
    assert [(t["from"], t["to"], t["guard"]) for t in data["transitions"]] == [
        (s, t, str(g)) for s, edges in enumerate(dfa.transitions) for g, t in edges]
    # guards are in the input syntax: each one parses
    from bmdp_mc.ltl import parse
    assert all(parse(t["guard"]).propositions for t in data["transitions"] if t["guard"] != "true")


def test_dot(capsys):
    assert main(["dfa", "F a", "--dot"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("digraph DFA {")
    assert '0 -> 1 [label="a"];' in out and "1 [shape=doublecircle];" in out


@pytest.mark.parametrize("formula, message", [
    ("F a & G b", "bmdp-mc dfa: error: not syntactically co-safe: G at column 7"),
    ("F(a & )", "bmdp-mc dfa: error: syntax error at line 1, column 7: unexpected ')'; expected one of: "),
    ("a $ b", "bmdp-mc dfa: error: syntax error at line 1, column 3: unexpected character '$'"),
])
def test_bad_input_exits_2_with_one_error_line(capsys, formula, message):
    assert main(["dfa", formula]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(message)


def test_json_and_dot_exclude_each_other(capsys):
    with pytest.raises(SystemExit) as info:
        main(["dfa", "F a", "--json", "--dot"])
    assert info.value.code == 2


def test_console_entry_point_runs_as_module():
    done = subprocess.run([sys.executable, "-m", "bmdp_mc.cli", "dfa", "F a | F !a", "--json"],
                          capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["states"] == 1


def test_prism_precedence_warning_names_both_readings(capsys):
    """bmdp_mc's own syntax keeps its reading; a formula PRISM reads otherwise gets a warning, not a refusal."""
    assert main(["dfa", "F a & F b"]) == 0
    captured = capsys.readouterr()
    assert "(F a) & (F b) in bmdp_mc" in captured.err and "F (a & (F b))" in captured.err
    assert captured.out.splitlines()[0] == "formula       F a & F b"
    assert to_dfa("F a & F b").num_states == 4  # both a and b eventually: bmdp_mc's reading
    assert main(["dfa", "(F a) & (F b)"]) == 0
    assert capsys.readouterr().err == ""
