"""PRISM's operator precedence for co-safe LTL (``parse(..., precedence="prism")``), checked against Storm,
and the ambiguity guard that keeps ``check`` from silently reading a PRISM property differently."""

from __future__ import annotations

import doctest
import json
import logging

import lark
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bmdp_mc import cli
from bmdp_mc.errors import LTLError, LTLSyntaxError, NotCoSafeError, PropertyError
from bmdp_mc.ltl import parse, prism_ambiguity, to_dfa
from bmdp_mc.ltl import prism as prism_module
from bmdp_mc.ltl.ast import And, Finally, Iff, Implies, Next, Not, Or, Prop, Until
from bmdp_mc.ltl.parser import PRECEDENCES, _grammar_text
from bmdp_mc.ltl.prism import explicit
from bmdp_mc.properties import parse_property

a, b, c = Prop("a"), Prop("b"), Prop("c")

# (text, Storm's parsed formula printed back: str(parse_properties(f"P=? [{text}]")[0].get_raw_formula())
# inside the brackets, recorded with stormpy 1.x; None: Storm rejects the text), and whether bmdp_mc's
# standard reading differs from Storm's (worked out by hand from the standard precedence).
STORM = [
    ('F "a" & F "b"', 'F ("a" & (F "b"))', True),
    ('F "a" & "b"', 'F ("a" & "b")', True),
    ('"a" U "b" & "c"', '"a" U ("b" & "c")', True),
    ('X "a" | "b"', 'X ("a" | "b")', True),
    ('!F "a"', '!F "a"', False),
    ('F "a" U "b"', '(F "a") U "b"', False),
    ('"a" U "b" | "c"', '"a" U ("b" | "c")', True),
    ('G "a" | F "b"', 'G ("a" | (F "b"))', True),
    ('!"a" U "b"', '(!"a") U "b"', False),
    ('"a" & F "b"', '"a" & (F "b")', False),
    ('("a" U "b") & "c"', '("a" U "b") & "c"', False),
    ('"a" | "b" & "c"', '"a" | ("b" & "c")', False),
    ('!"a" & "b"', '(!"a") & "b"', False),
    ('X X "a" & "b"', 'X X ("a" & "b")', True),
    ('"a" U F "b" & "c"', '"a" U (F ("b" & "c"))', True),
    ('"a" U X "b"', '"a" U (X "b")', False),
    ('F G "a"', 'F G "a"', False),
    ('true U "a"', 'true U "a"', False),
    ('!("a" U "b")', '!("a" U "b")', False),
    ('"a" & ("b" U "c")', '"a" & ("b" U "c")', False),
    ('"a" & "b" U "c"', '("a" & "b") U "c"', True),
    ('!F "a" & "b"', '!F ("a" & "b")', True),
    ('"a" & !F "b" & "c"', '"a" & (!F ("b" & "c"))', True),
    ('F "a" | "b" & F "c"', 'F ("a" | ("b" & (F "c")))', True),
    ('X "a" U "b"', '(X "a") U "b"', False),
    ('"a" & "b" | "c"', '("a" & "b") | "c"', False),
    ('!"a" U "b" & "c"', '(!"a") U ("b" & "c")', True),
    ('F !"a" & "b"', 'F ((!"a") & "b")', True),
    ('"a" | F "b" & "c"', '"a" | (F ("b" & "c"))', True),
    ('F "a" & F "b" & F "c"', 'F ("a" & (F ("b" & (F "c"))))', True),
    ('("a" | "b") & F "c"', '("a" | "b") & (F "c")', False),
    ('F ("a" & X F "b")', 'F ("a" & (X F "b"))', False),
    ('X "a" & X "b"', 'X ("a" & (X "b"))', True),
    ('"a" U X "b" & "c"', '"a" U (X ("b" & "c"))', True),
    ('"a" & "b" & "c"', '("a" & "b") & "c"', False),
    ('G !"a" | F "b"', 'G ((!"a") | (F "b"))', True),
    ('"a" | "b" U "c"', '("a" | "b") U "c"', True),
    ('!X "a" & "b"', '!X ("a" & "b")', True),
    ('X !"a" & "b"', 'X ((!"a") & "b")', True),
    ('"a" & X "b" U "c"', '("a" & (X "b")) U "c"', True),
    ('X "a" & "b" U "c"', '(X ("a" & "b")) U "c"', True),
    ('"a" & F "b" U "c"', '("a" & (F "b")) U "c"', True),
    ('!F "a" U "b"', '(!F "a") U "b"', False),
    ('"a" | !X "b" U "c"', '("a" | (!X "b")) U "c"', True),
    ('"a" U ("b" U "c")', '"a" U ("b" U "c")', False),
    ('("a" U "b") U "c"', '("a" U "b") U "c"', False),
    ('!("a" U "b") & "c"', '(!("a" U "b")) & "c"', False),
    ('"a" & ("b") U "c"', '("a" & "b") U "c"', True),
    ('F ("a" U "b") & "c"', 'F (("a" U "b") & "c")', True),
    ('("a" U "b") & ("c" U "d")', '("a" U "b") & ("c" U "d")', False),
    ('G "a" U "b"', '(G "a") U "b"', False),
    ('"a" & G "b" | "c"', '"a" & (G ("b" | "c"))', True),
    ('"a" U "b" & F "c"', '"a" U ("b" & (F "c"))', True),
    ('!!"a"', '!!"a"', False),
    ('"a"', '"a"', False),
    ('true', 'true', False),
    ('(F "a") & (F "b")', '(F "a") & (F "b")', False),
    ('F ("a" & (F "b"))', 'F ("a" & (F "b"))', False),
    ('"a" U "b" U "c"', None, True),
    ('F "a" U "b" U "c"', None, True),
    ('"a" U "b" U "c" U "d"', None, True),
]

PHI_G = '(!"p9" U ("p1"|"p3")) & (!"p9" U ("p2"|"p4")) & (!"p9" U ("p5"|"p6"|"p7"|"p8")) & F "p9"'
PHI_S = 'F(("p1"|"p3") & X F(("p2"|"p4") & X F(("p5"|"p6"|"p7"|"p8") & X F "p9")))'
STORM_PHI = {
    PHI_G: '((((!"p9") U ("p1" | "p3")) & ((!"p9") U ("p2" | "p4"))) & ((!"p9") U ((("p5" | "p6") | "p7") | "p8")))'
           ' & (F "p9")',
    PHI_S: 'F (("p1" | "p3") & (X F (("p2" | "p4") & (X F (((("p5" | "p6") | "p7") | "p8") & (X F "p9"))))))',
}


def flat(formula):
    """``formula`` with nested & and | merged (Storm's & and | are binary, ours n-ary)."""
    if isinstance(formula, (And, Or)):
        args = []
        for arg in map(flat, formula.args):
            args.extend(arg.args if type(arg) is type(formula) else (arg,))
        return type(formula)(tuple(args))
    if not formula.children:
        return formula
    return type(formula)(*map(flat, formula.children))


def storm_reading(text: str) -> str | None:
    """Storm's parse of ``P=? [text]`` printed back (inside the brackets); ``None`` if Storm rejects it."""
    stormpy = pytest.importorskip("stormpy")
    try:
        prop = stormpy.parse_properties(f"P=? [{text}]")[0]
    except RuntimeError:
        return None
    raw = str(prop.get_raw_formula())
    assert raw.startswith("P=? [") and raw.endswith("]"), raw
    return raw[len("P=? ["):-1]


def storm_tree(printed: str):
    """The formula Storm printed, parsed (Storm prints every binary operand in parentheses)."""
    tree = parse(printed, cosafe=False, precedence="prism")
    assert parse(printed, cosafe=False) == tree, printed  # unambiguous under both precedences
    return flat(tree)


# ---- the PRISM reading is Storm's ------------------------------------------------------------------

@pytest.mark.parametrize("text, printed, ambiguous", STORM)
def test_prism_reading_is_storms(text, printed, ambiguous):
    if printed is None:
        with pytest.raises(LTLSyntaxError, match="non-associative in PRISM's precedence"):
            parse(text, cosafe=False, precedence="prism")
    else:
        assert flat(parse(text, cosafe=False, precedence="prism")) == storm_tree(printed)


@pytest.mark.parametrize("text, printed, ambiguous", STORM)
def test_standard_reading_differs_from_storm_exactly_where_expected(text, printed, ambiguous):
    standard = parse(text, cosafe=False)  # the standard grammar accepts all of them (U right-associative)
    if printed is None:
        assert ambiguous
    else:
        assert (flat(standard) != storm_tree(printed)) == ambiguous


@pytest.mark.parametrize("text, printed, ambiguous", STORM)
def test_ambiguity_detector_flags_exactly_the_differing_ones(text, printed, ambiguous):
    why = prism_ambiguity(text)
    assert (why is not None) == ambiguous
    if why is not None:
        assert "\n" not in why and why.startswith(repr(text)) and why.endswith("; add parentheses")


@pytest.mark.parametrize("text, printed", [(t, p) for t, p, _ in STORM] + list(STORM_PHI.items()))
def test_recorded_table_is_what_storm_says(text, printed):
    assert storm_reading(text) == printed


def test_standard_readings_by_hand():
    assert parse('F "a" & F "b"') == And((Finally(a), Finally(b)))
    assert parse('F "a" & F "b"', precedence="prism") == Finally(And((a, Finally(b))))
    assert parse("a U b & c", cosafe=False) == And((Until(a, b), c))
    assert parse("a U b & c", precedence="prism") == Until(a, And((b, c)))
    assert parse("X a | b", precedence="prism") == Next(Or((a, b)))
    assert parse("a & F b | c", precedence="prism") == And((a, Finally(Or((b, c)))))
    assert parse("!F a & b", cosafe=False, precedence="prism") == Not(Finally(And((a, b))))
    assert parse("a & b & c", precedence="prism") == And((a, b, c))  # chains stay flat, as in standard


@pytest.mark.parametrize("phi", [PHI_G, PHI_S, PHI_G.replace('"', ""), PHI_S.replace('"', "")])
def test_paper_formulas_are_not_ambiguous(phi):
    assert prism_ambiguity(phi) is None
    standard = parse(phi)
    assert parse(phi, precedence="prism") == standard
    if '"' in phi:
        assert flat(standard) == storm_tree(STORM_PHI[phi])
    assert to_dfa(parse(phi, precedence="prism")).num_states == (10 if "U" in phi else 5)


def test_messages():
    assert prism_ambiguity('F "a" & F "b"') == (
        '\'F "a" & F "b"\' reads as (F "a") & (F "b") in bmdp_mc but as F ("a" & (F "b")) in Storm '
        "(PRISM needs parentheses there); add parentheses")
    assert prism_ambiguity('X "a" | "b"') == (
        '\'X "a" | "b"\' reads as (X "a") | "b" in bmdp_mc but as X ("a" | "b") in PRISM and Storm; add parentheses')
    assert prism_ambiguity('"a" U "b" & "c"') == (
        '\'"a" U "b" & "c"\' reads as ("a" U "b") & "c" in bmdp_mc but as "a" U ("b" & "c") in PRISM and Storm; '
        "add parentheses")
    assert prism_ambiguity('"a" U "b" U "c"') == (
        '\'"a" U "b" U "c"\' reads as "a" U ("b" U "c") in bmdp_mc but is a syntax error with PRISM\'s precedence '
        "(U R W M are non-associative there); add parentheses")
    assert prism_ambiguity("X a | b") == "'X a | b' reads as (X a) | b in bmdp_mc but as X (a | b) in PRISM and Storm; add parentheses"
    assert prism_ambiguity("a M b & c").endswith("but as a M (b & c) with PRISM's precedence; add parentheses")


def test_both_readings_in_the_message_can_be_pasted_back():
    for text, _, ambiguous in STORM:
        if not ambiguous or text.count("U") > 1:
            continue
        std, prism = parse(text, cosafe=False), parse(text, cosafe=False, precedence="prism")
        why = prism_ambiguity(text)
        shown_std = why.split(" reads as ", 1)[1].split(" in bmdp_mc but as ")[0]
        assert parse(shown_std, cosafe=False) == std == parse(shown_std, cosafe=False, precedence="prism")
        assert explicit(prism, {"a", "b", "c"}) in why
        assert prism_ambiguity(shown_std) is None


def test_neither_reading_parses_gives_none():
    for text in ["a &", "a # b", "", "(a", 'F "go al"', 42]:
        assert prism_ambiguity(text) is None
        with pytest.raises(LTLSyntaxError):
            parse(text, precedence="prism")


# ---- => and <=> ------------------------------------------------------------------------------------

def test_prism_arrow_spellings():
    for prec in PRECEDENCES:
        assert parse("a => F b", precedence=prec) == parse("a -> F b", precedence=prec) == Implies(a, Finally(b))
        assert parse("a <=> b", cosafe=False, precedence=prec) == Iff(a, b)
    # standard: -> right-associative and tighter than <->; PRISM: <=> tighter than =>, both left-associative
    assert parse("a => b => c", cosafe=False) == Implies(a, Implies(b, c))
    assert parse("a => b => c", cosafe=False, precedence="prism") == Implies(Implies(a, b), c)
    assert parse("a <=> b => c", cosafe=False) == Iff(a, Implies(b, c))
    assert parse("a <=> b => c", cosafe=False, precedence="prism") == Implies(Iff(a, b), c)
    assert parse("a <=> b <=> c", cosafe=False, precedence="prism") == Iff(Iff(a, b), c)
    assert prism_ambiguity('"a" => F "b"') is None
    assert prism_ambiguity('"a" => "b" => "c"') == (
        '\'"a" => "b" => "c"\' reads as "a" => ("b" => "c") in bmdp_mc but as ("a" => "b") => "c" in PRISM; '
        "add parentheses")
    assert prism_ambiguity('"a" <=> "b" => "c"').endswith('but as ("a" <=> "b") => "c" in PRISM; add parentheses')
    assert to_dfa('"a" => F "b"').num_states == to_dfa("!a | F b").num_states == 3
    assert str(parse("a => F b")) == "a -> F b"


def test_unknown_precedence():
    with pytest.raises(ValueError, match="unknown precedence 'storm'"):
        parse("F a", precedence="storm")


def test_prism_errors_are_documented_and_positioned():
    with pytest.raises(LTLSyntaxError) as info:
        parse("a U b U c", precedence="prism")
    assert (info.value.line, info.value.column, info.value.text) == (1, 7, "U")
    with pytest.raises(NotCoSafeError, match="not syntactically co-safe: G at column 5"):
        parse("a & G b | c", precedence="prism")
    deep = "(" * 300 + "a" + ")" * 300
    with pytest.raises(LTLSyntaxError, match="nested more than"):
        parse(deep, precedence="prism")
    assert prism_ambiguity(deep) is None


def test_grammars_have_no_lalr_conflicts(caplog):
    for name in PRECEDENCES.values():
        caplog.clear()
        with caplog.at_level(logging.DEBUG, logger="lark"):
            lark.Lark(_grammar_text(name), parser="lalr", debug=True)
        assert not [r for r in caplog.records if "conflict" in r.getMessage().lower()], name
    assert "cosafe_ltl_prism.lark" in PRECEDENCES.values()


def test_module_doctests():
    assert doctest.testmod(prism_module).failed == 0


# ---- random formulas against Storm and round trips ------------------------------------------------

def _texts():
    """Formula text with parentheses left out at random (labels only: Storm parses true/false as
    expressions, so "false | false & "c"" is (false | false) & "c" there, not PRISM's reading)."""
    atom = st.sampled_from(['"a"', '"b"', '"c"'])
    return st.recursive(atom, lambda inner: st.one_of(
        st.tuples(st.sampled_from(["!", "X ", "F ", "G "]), inner).map("".join),
        st.tuples(inner, st.sampled_from([" & ", " | ", " U "]), inner).map("".join),
        inner.map(lambda t: f"({t})"),
    ), max_leaves=8)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_texts())
def test_random_texts_read_as_storm_reads_them(text):
    printed = storm_reading(text)
    try:
        ours = parse(text, cosafe=False, precedence="prism")
    except LTLSyntaxError:
        ours = None
    assert (printed is None) == (ours is None), (text, printed)
    if printed is None:
        return
    assert flat(ours) == storm_tree(printed), text
    if prism_ambiguity(text) is None:  # what check accepts is what Storm computes
        assert flat(parse(text, cosafe=False)) == storm_tree(printed), text


def _trees():
    atoms = st.sampled_from([a, b, c])
    unary = [Not, Next, Finally]
    binary = [Until, Implies, Iff]
    return st.recursive(atoms, lambda inner: st.one_of(
        st.tuples(st.sampled_from(unary), inner).map(lambda p: p[0](p[1])),
        st.tuples(st.sampled_from(binary), inner, inner).map(lambda p: p[0](p[1], p[2])),
        st.lists(inner, min_size=2, max_size=3).map(lambda xs: And(tuple(xs))),
        st.lists(inner, min_size=2, max_size=3).map(lambda xs: Or(tuple(xs))),
    ), max_leaves=10)


@settings(max_examples=300, deadline=None)
@given(_trees(), st.booleans())
def test_explicit_text_reads_the_same_under_both(tree, quote):
    arrows = {"=>": quote, "<=>": quote}
    text = explicit(tree, {"a", "b", "c"} if quote else set(), prism_arrows=arrows)
    assert parse(text, cosafe=False) == tree
    assert parse(text, cosafe=False, precedence="prism") == tree
    assert prism_ambiguity(text) is None


_TOKENS = ["a", '"b"', "true", "!", "&", "&&", "|", "||", "->", "=>", "<->", "<=>", "X", "F", "G", "U", "R", "W",
           "M", "(", ")", "(", ")", "=", "<", "#"]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(_TOKENS), max_size=12).map(" ".join))
def test_fuzz_prism_reading(text):
    try:
        prism = parse(text, cosafe=False, precedence="prism")
    except LTLSyntaxError as exc:
        prism, error = None, exc
        assert isinstance(exc, LTLError) and "\n" not in str(exc)
    try:
        standard = parse(text, cosafe=False)
    except LTLSyntaxError:
        standard = None
    if prism is not None:  # PRISM's language is inside the standard one ...
        assert standard is not None, text
    elif standard is not None:  # ... and only non-associative U R W M chains are left out
        assert "non-associative" in str(error), text
    why = prism_ambiguity(text)
    assert (why is None) == (standard == prism)
    assert why is None or "\n" not in why


# ---- check: ambiguous PRISM properties are refused -------------------------------------------------

B_BEFORE_A = """mdp
module m
  s : [0..2] init 0;
  [go] s=0 -> (s'=1);
  [go] s=1 -> (s'=2);
  [stay] s=2 -> true;
endmodule
label "a" = s=2;
label "b" = s=1;
"""


@pytest.fixture
def b_before_a(tmp_path):
    path = tmp_path / "model.prism"
    path.write_text(B_BEFORE_A)
    return path


def test_property_parser_reads_ltl_the_prism_way():
    prop = parse_property('Pmax=? [F "a" & F "b"]')
    assert prop.kind == "ltl" and prop.path == 'F "a" & F "b"'
    assert parse_property('Pmax=? [(F "a") & (F "b")]').kind == "ltl"
    assert parse_property('Pmax=? [F ("a" & (F "b"))]').kind == "ltl"
    assert parse_property(f"Pmax=? [{PHI_G}]").kind == "ltl"
    assert parse_property(f"Pmax=? [{PHI_S}]").kind == "ltl"
    with pytest.raises(PropertyError, match="non-associative"):
        parse_property('Pmax=? ["a" U "b" U X "c"]')


def test_cli_check_reads_the_bare_text_as_prism_and_storm_do(b_before_a, capsys):
    """No refusal: 'F "a" & F "b"' is F ("a" & (F "b")), the value Storm gives the same text (0 here, where
    the PRISM-unaware reading (F "a") & (F "b") would give 1)."""
    assert cli.main(["check", str(b_before_a), 'Pmax=? [F "a" & F "b"]', "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["lower"] == data["upper"] == 0.0
    assert storm_value(b_before_a, 'F "a" & F "b"') == 0.0


@pytest.mark.parametrize("path, value", [('(F "a") & (F "b")', 1.0), ('F ("a" & (F "b"))', 0.0)])
def test_cli_check_parenthesised_forms_agree_with_storm(b_before_a, capsys, path, value):
    assert cli.main(["check", str(b_before_a), f"Pmax=? [{path}]", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["lower"] == pytest.approx(value) and data["upper"] == pytest.approx(value)
    assert storm_value(b_before_a, path) == pytest.approx(value)


def test_storm_checks_the_bare_text_as_f_a_and_f_b_nested(b_before_a):
    # the silent disagreement the guard prevents: Storm's value of the bare text is that of F ("a" & (F "b"))
    assert storm_value(b_before_a, 'F "a" & F "b"') == 0.0


def storm_value(model_path, path: str) -> float:
    stormpy = pytest.importorskip("stormpy")
    program = stormpy.parse_prism_program(str(model_path))
    props = stormpy.parse_properties(f"Pmax=? [{path}]", program)
    model = stormpy.build_model(program, props)
    return float(stormpy.model_checking(model, props[0]).get_value(model.initial_states[0]))


def test_dfa_command_keeps_the_standard_reading(capsys):
    assert cli.main(["dfa", 'F "a" & F "b"', "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["states"] == 4
    assert to_dfa("F a & F b").num_states == 4  # (F a) & (F b): the coverage automaton, not F (a & F b) (3)
    assert to_dfa(parse("F a & F b", precedence="prism")).num_states == 3
