"""PRISM-syntax probability queries: the reachability forms, LTL classification and errors."""

import pytest

from bmdp_mc.errors import PropertyError
from bmdp_mc.properties import parse_property


@pytest.mark.parametrize(
    "text, operator, target, constraint, steps",
    [
        ('Pmax=? [F "goal"]', "max", "goal", None, None),
        ('Pmin=? ["a" U "goal"]', "min", "goal", "a", None),
        ('Pmax=? [F<=20 "goal"]', "max", "goal", None, 20),
        ('  Pmin =?[ "safe"U<=3"goal" ] ', "min", "goal", "safe", 3),
        ('Pmax=? [true U "goal"]', "max", "goal", None, None),
        ('Pmax=? [F<5 "goal"]', "max", "goal", None, 4),
        ('Pmax=? [F "a label with spaces"]', "max", "a label with spaces", None, None),
    ],
)
def test_reachability_forms(text, operator, target, constraint, steps):
    prop = parse_property(text)
    assert (prop.kind, prop.operator, prop.target, prop.constraint, prop.steps) == ("reach", operator, target, constraint, steps)
    assert prop.maximize == (operator == "max")
    assert prop.text == text.strip()
    again = parse_property(prop.to_prism())
    assert (again.operator, again.target, again.constraint, again.steps) == (operator, target, constraint, steps)


def test_path_formula_is_kept_verbatim_and_labels_listed():
    prop = parse_property('Pmax=? [ "a" U<=7 "goal" ]')
    assert prop.path == '"a" U<=7 "goal"'
    assert prop.labels == ("a", "goal")


@pytest.mark.parametrize(
    "text",
    [
        'Pmax=? [(!"p9" U "p1") & F "p9"]', 'Pmin=? [F ("a" & F "b")]', 'Pmax=? [X F "a"]', 'Pmax=? ["a" M "b"]',
        'Pmax=? [(X "a") -> (F "b")]', 'Pmax=? [(X "a") <-> (F "b")]', 'Pmax=? [(X "a") <=> (F "b")]',
        'Pmax=? [(X "a") => (F "b")]',
    ],
)
def test_other_path_formulas_are_ltl(text):
    prop = parse_property(text)
    assert prop.kind == "ltl"
    assert (prop.target, prop.constraint, prop.steps) == (None, None, None)
    assert prop.to_prism() == text


def test_negated_label_constraint_is_plain_until():
    prop = parse_property('Pmax=? [!"trap" U "goal"]')
    assert (prop.kind, prop.constraint, prop.target) == ("reach", '!"trap"', "goal")
    assert prop.labels == ("trap", "goal")


def test_with_steps_bounds_a_query():
    prop = parse_property('Pmin=? ["a" U "goal"]').with_steps(100)
    assert (prop.steps, prop.constraint, prop.target) == (100, "a", "goal")
    assert prop.text == 'Pmin=? ["a" U<=100 "goal"]'
    with pytest.raises(PropertyError, match="only reachability"):
        parse_property('Pmax=? [F ("a" & F "b")]').with_steps(3)


@pytest.mark.parametrize(
    "text, message",
    [
        ('P>=1.5 [F "goal"]', "probability bound must be a number in \\[0, 1\\]"),
        ('P>=0.5 F "goal"', "expected Pmax=\\? \\[path formula\\]"),
        ('Pmax=? F "goal"', "expected Pmax=\\? \\[path formula\\]"),
        ('Pavg=? [F "goal"]', "expected Pmax"),
        ("Pmax=? [F goal &]", "cannot parse the path formula 'F goal &'"),
        ('Pmax=? [F<=k "goal"]', "undefined constant 'k'"),
        ('Pmax=? [F<=1.5 "goal"]', "step bound must be an integer"),
        ('R{"r"}max=? [F<=3 "goal"]', "use C<=k"),
        ('R{"r"}max=? [S]', "expected F phi"),
        ('R{r}max=? [F "goal"]', "quoted reward structure name"),
        ("Pmax=? []", "cannot parse the path formula ''"),
        ('Pmax=? [F<0 "goal"]', "step bound < 0"),
    ],
)
def test_errors_name_the_query(text, message):
    with pytest.raises(PropertyError, match=message):
        parse_property(text)


@pytest.mark.parametrize(
    "text, temporal, target, constraint, steps",
    [
        ('Pmax=? [X s=1]', "X", "s=1", None, None),
        ('Pmin=? [G "safe"]', "G", "safe", None, None),
        ('Pmin=? [G<=4 s<2]', "G", "s<2", None, 4),
        ('Pmax=? [(G !s=1)]', "G", "!s=1", None, None),
        ('Pmax=? ["a" W "b"]', "W", "b", "a", None),
        ('Pmax=? ["a" W<=3 "b"]', "W", "b", "a", 3),
        ('Pmin=? ["a" R "b"]', "R", "b", "a", None),
        ('Pmin=? ["a" R<5 "b"]', "R", "b", "a", 4),
    ],
)
def test_pctl_path_formulas(text, temporal, target, constraint, steps):
    prop = parse_property(text)
    assert (prop.kind, prop.temporal, prop.target, prop.constraint, prop.steps) == ("pctl", temporal, target, constraint, steps)
    again = parse_property(prop.to_prism())
    assert (again.kind, again.temporal, again.steps) == ("pctl", temporal, steps)


@pytest.mark.parametrize(
    "text, bound, operator",
    [('P>=0.5 [F "goal"]', (">=", 0.5), "min"), ('P>0 [F "goal"]', (">", 0.0), "min"),
     ('P<=0.25 [G "safe"]', ("<=", 0.25), "max"), ('P<1-0.5 [F "goal"]', ("<", 0.5), "max")],
)
def test_bound_queries_are_robust(text, bound, operator):
    """P>=p holds when the least probability (controller and nature minimising) is >= p; P<p when the
    greatest is < p."""
    prop = parse_property(text)
    assert (prop.bound, prop.operator, prop.nature) == (bound, operator, operator)


def test_prism_precedence_in_check_queries():
    """PRISM's own test property reads as PRISM reads it: X F ("goal1" | "goal2"), no ambiguity refusal."""
    prop = parse_property('R{"r"}min=? [ X F "goal1"|"goal2" ]')
    assert prop.kind == "ltl_reward"
    prop = parse_property('Pmax=? [F "a" & F "b"]')
    assert prop.kind == "ltl"


@pytest.mark.parametrize(
    "text, ltl, atoms",
    [
        ("Pmin=? [ X F s>=2 ]", 'X F "__atom0"', ["s>=2"]),
        ('Pmax=? [ (s=0|s=1) U X "goal" ]', '"__atom0" U X "goal"', ["(s=0|s=1)"]),
        ("Pmax=? [ (F s=2) & (F s=5) ]", '( F "__atom0" ) & ( F "__atom1" )', ["s=2", "s=5"]),
        ('Pmax=? [ !(s=3) U ("a" | F s=4) ]', '! "__atom0" U ( "a" | F "__atom1" )', ["(s=3)", "s=4"]),
        ("Pmax=? [ F s=1 & X F s=1 ]", '"__atom0"', None),
        ('R{"r"}min=? [ X F x+1>=N ]', 'X F "__atom0"', ["x+1>=N"]),
    ],
)
def test_ltl_atoms_may_be_state_formulas(text, ltl, atoms):
    # PRISM's LTL takes state formulas as atoms (X F s>=2 in PRISM's dtmc_pctl.prism.cosafe.props)
    prop = parse_property(text)
    if atoms is None:  # one atom written twice is one label
        assert prop.kind == "ltl" and prop.ltl == 'F "__atom0" & X F "__atom0"'
        return
    assert prop.kind in ("ltl", "ltl_reward")
    assert prop.ltl == ltl and [f.text for _, f in prop.atoms] == atoms
    assert prop.to_prism() == text.replace("=? [ ", "=? [").replace(" ]", "]")


def test_ltl_atom_errors_stay_errors():
    for text in ("Pmax=? [F goal &]", "Pmax=? [X (s=1]", "Pmax=? [s=1 U]"):
        with pytest.raises(PropertyError):
            parse_property(text)
