"""Exports never refuse a valid model: a name the format cannot hold is written under a deterministic legal
one, with one warning line on stderr and the mapping in the file. Round trips through Storm of models
with numeric actions (Storm's own DRN style) and ``deadlock`` labels give the hand-worked values."""

import logging
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import pytest

import bmdp_mc
from bmdp_mc import IMDP
from bmdp_mc.cli import main
from bmdp_mc.io import export, legal_names, read_explicit
from bmdp_mc.io.stormpy_models import read_drn, read_prism, read_umb

pytest.importorskip("stormpy")

#: An IMDP in the style of Storm's test files: numeric actions, a ``deadlock`` label on an absorbing state.
#: Pmax=? [F "goal"]: action 1 is best for both resolutions (x = p1 + p3 x / 2): lower 0.5 / 0.75 = 2/3
#: (p1 = 0.5, p3 = 0.5), upper 0.6 / 0.8 = 3/4 (p1 = 0.6, p3 = 0.4). Pmax=? [F "deadlock"]: action 0,
#: lower 0.3 and upper 0.7 (action 1 gives at most 0.25 resp. 1/3).
NUMERIC_DRN = """\
// numeric actions and a deadlock label
@type: MDP
@value_type: double-interval
@parameters

@reward_models

@nr_states
4
@nr_choices
5
@model
state 0 init
\taction 0
\t\t1 : [0.3, 0.7]
\t\t2 : [0.3, 0.7]
\taction 1
\t\t1 : [0.5, 0.6]
\t\t3 : [0.4, 0.5]
state 1 goal
\taction 0
\t\t1 : [1, 1]
state 2 deadlock
\taction 0
\t\t2 : [1, 1]
state 3
\taction 0
\t\t0 : [0.5, 0.5]
\t\t2 : [0.5, 0.5]
"""
NUMERIC_VALUES = {"goal": (Fraction(2, 3), Fraction(3, 4)), "deadlock": (Fraction(3, 10), Fraction(7, 10))}

#: An interval DTMC as Storm exports one (``@type: DTMC``, no value type, ``action 0`` everywhere), with
#: ``target`` and ``deadlock`` labels. P=? [F "target"]: x = p01 + p02 p20 x, lower 0.97 / (1 - 0.03 * 0.9),
#: upper 0.99 / (1 - 0.01 * 0.95); P=? [F "deadlock"]: y = p02 (p23 + p20 y), lower 0.01 * 0.05 /
#: (1 - 0.01 * 0.95), upper 0.03 * 0.1 / (1 - 0.03 * 0.9).
DTMC_DRN = """\
// Original model type: DTMC
@type: DTMC
@parameters

@reward_models

@nr_states
4
@nr_choices
4
@model
state 0 init
\taction 0
\t\t1 : [0.97, 0.99]
\t\t2 : [0.01, 0.03]
state 1 target
\taction 0
\t\t1 : [1, 1]
state 2
\taction 0
\t\t0 : [0.9, 0.95]
\t\t3 : [0.05, 0.1]
state 3 deadlock
\taction 0
\t\t3 : [1, 1]
"""
F = Fraction
DTMC_VALUES = {
    "target": (F("0.97") / (1 - F("0.03") * F("0.9")), F("0.99") / (1 - F("0.01") * F("0.95"))),
    "deadlock": (F("0.01") * F("0.05") / (1 - F("0.01") * F("0.95")), F("0.03") * F("0.1") / (1 - F("0.03") * F("0.9"))),
}

READERS = {"prism": read_prism, "drn": read_drn, "umb": read_umb}
SUFFIX = {"prism": ".prism", "drn": ".drn", "umb": ".umb", "explicit": ".tra"}


def close(got: float, want: Fraction, rel: float) -> bool:
    return abs(got - float(want)) <= rel * float(want)


@pytest.fixture
def numeric_drn(tmp_path) -> Path:
    path = tmp_path / "numeric.drn"
    path.write_text(NUMERIC_DRN)
    return path


# ---------------------------------------------------------------------- the rules
def mixed_model() -> IMDP:
    """Actions and labels that each format can or cannot hold, and clashes with legal names."""
    return IMDP.from_dict(
        {0: {"a0": {1: 1.0}, "0": {0: 1.0}, "a-b": {1: 1.0}, "a_b": {0: 1.0}, "module": {1: 1.0}, "": {0: 1.0}},
         1: {"0": {1: 1.0}}},
        labels={"deadlock": [1], "init": [0, 1], "2x": [1], "a b": [0], "deadlock_": [0], "goal": [1]},
        initial=0,
    )


@pytest.mark.parametrize("fmt, actions, labels", [
    ("prism", {"0": "a0_2", "a-b": "a_b_2", "module": "module_"},
     {"deadlock": "deadlock__2", "init": "init_", "2x": "l2x", "a b": "a_b"}),
    ("explicit", {"0": "a0_2", "a-b": "a_b_2", "module": "module_"},
     {"deadlock": "deadlock__2", "init": "init_", "2x": "l2x", "a b": "a_b"}),
    ("drn", {}, {"init": "init_", "a b": "a_b"}),
    ("umb", {}, {"init": "init_"}),
])
def test_legal_names_per_format(fmt, actions, labels):
    model = mixed_model()
    names, written, renaming = legal_names(model, fmt)
    assert dict(renaming.actions) == actions and dict(renaming.labels) == labels
    assert names == tuple(actions.get(a, a) for a in model.action_names)
    assert list(written) == [labels.get(k, k) for k in model.labels]  # model order, masks kept
    for new, old in zip(written, model.labels):
        assert written[new] is model.labels[old]
    assert len(set(names)) == len(names) and len(set(written)) == len(written)
    assert legal_names(model, fmt)[2] == renaming  # deterministic


def test_every_format_writes_the_mixed_model(tmp_path):
    """Nothing is refused; the written names are what the readers give back."""
    model = mixed_model()
    for fmt in ("prism", "explicit", "drn", "umb"):
        path = tmp_path / f"m{SUFFIX[fmt]}"
        export(model, path, fmt)
        names, written, _ = legal_names(model, fmt)
        loaded = read_explicit(path) if fmt == "explicit" else READERS[fmt](path)
        got = {k for k, v in loaded.labels.items() if v.any()} - {"init"}
        assert got == {k for k, v in written.items() if v.any()}, fmt
        assert set(loaded.action_names) == (set(names) - {""}) | {"c5"}, fmt  # unnamed: named by position


# ---------------------------------------------------------------------- numeric actions, deadlock, CLI
@pytest.mark.parametrize("fmt", ["prism", "drn", "umb", "explicit"])
def test_numeric_actions_and_deadlock_label(tmp_path, caplog, numeric_drn, fmt):
    out = tmp_path / f"out{SUFFIX[fmt]}"
    with caplog.at_level(logging.WARNING, logger="bmdp_mc.io"):
        assert main(["export", str(numeric_drn), "-f", fmt, "-o", str(out)]) == 0
    warnings = [r.getMessage() for r in caplog.records if r.name == "bmdp_mc.io"]
    renames = fmt in ("prism", "explicit")
    if renames:  # one line naming each change and where the mapping is
        assert len(warnings) == 1 and "\n" not in warnings[0]
        assert "action '0' -> 'a0', action '1' -> 'a1', label 'deadlock' -> 'deadlock_'" in warnings[0]
        mapping = (tmp_path / "out.tra.note") if fmt == "explicit" else out
        text = mapping.read_text()
        assert str(mapping) in warnings[0]
        for line in ("action '0' -> 'a0'", "action '1' -> 'a1'", "label 'deadlock' -> 'deadlock_'"):
            assert line in text
    else:  # Storm's DRN and UMB hold numeric actions and a deadlock label as they are
        assert warnings == []
    loaded = read_explicit(out) if fmt == "explicit" else READERS[fmt](out)
    assert sorted(loaded.action_names) == (["a0", "a1"] if renames else ["0", "1"])
    deadlock = "deadlock_" if renames else "deadlock"
    engine = "native" if fmt == "explicit" else "storm"  # Storm does not read PRISM's explicit format
    for label, (lo, hi) in NUMERIC_VALUES.items():
        name = deadlock if label == "deadlock" else label
        result = bmdp_mc.check(out, f'Pmax=? [F "{name}"]', engine=engine)
        assert close(result.lower, lo, 1e-6) and close(result.upper, hi, 1e-6), (label, result.lower, result.upper)


def test_numeric_source_values_are_the_hand_worked_ones(numeric_drn):
    """The oracle itself: native and Storm on the source give the fractions."""
    for label, (lo, hi) in NUMERIC_VALUES.items():
        result = bmdp_mc.check(numeric_drn, f'Pmax=? [F "{label}"]', engine="both")
        assert result.agrees is True
        assert close(result.lower, lo, 2e-6) and close(result.upper, hi, 2e-6)


@pytest.mark.parametrize("fmt", ["prism", "drn", "umb"])
def test_interval_dtmc_with_deadlock_through_storm(tmp_path, fmt):
    source = tmp_path / "brp_like.drn"
    source.write_text(DTMC_DRN)
    out = tmp_path / f"out{SUFFIX[fmt]}"
    assert main(["export", str(source), "-f", fmt, "-o", str(out)]) == 0
    deadlock = "deadlock_" if fmt == "prism" else "deadlock"
    assert ("label 'deadlock' -> 'deadlock_'" in out.read_text(errors="replace")) == (fmt == "prism")
    for label, (lo, hi) in DTMC_VALUES.items():
        name = deadlock if label == "deadlock" else label
        for src, prop in ((source, f'P=? [F "{label}"]'), (out, f'Pmax=? [F "{name}"]')):
            result = bmdp_mc.check(src, prop, engine="storm")
            assert close(result.lower, lo, 1e-6) and close(result.upper, hi, 1e-6), (src, label)
        native = bmdp_mc.check(out, f'Pmax=? [F "{name}"]')
        assert close(native.lower, lo, 2e-6) and close(native.upper, hi, 2e-6)


def test_prism_model_with_a_real_deadlock(tmp_path):
    """Storm fixes a PRISM deadlock with a self-loop and labels it ``deadlock``: the export keeps the loop
    and the label's states under ``deadlock_``."""
    source = tmp_path / "dead.prism"
    source.write_text(
        "mdp\nmodule m\n  s : [0..2] init 0;\n"
        "  [go] s=0 -> [0.25,0.5]:(s'=1) + [0.5,0.75]:(s'=2);\n  [stay] s=1 -> [1,1]:true;\nendmodule\n"
        'label "goal" = s=1;\n'
    )
    model = bmdp_mc.checking.load_model(source)
    assert model.labels["deadlock"].sum() == 1
    out = tmp_path / "out.prism"
    assert main(["export", str(source), "-f", "prism", "-o", str(out)]) == 0
    assert "label 'deadlock' -> 'deadlock_'" in out.read_text()
    for prop, want in (('Pmax=? [F "goal"]', (0.25, 0.5)), ('Pmax=? [F "deadlock_"]', (0.5, 0.75))):
        result = bmdp_mc.check(out, prop, engine="both")
        assert result.agrees is True and (result.lower, result.upper) == pytest.approx(want, rel=2e-6)


def test_cli_rename_warning_is_one_stderr_line(tmp_path, numeric_drn):
    out = subprocess.run(
        [sys.executable, "-m", "bmdp_mc.cli", "export", str(numeric_drn), "-f", "prism", "-o", str(tmp_path / "x.prism")],
        capture_output=True, text=True, check=False,
    )
    assert out.returncode == 0, out.stderr
    assert out.stderr.splitlines() == [
        "warning: PRISM-language export: renamed action '0' -> 'a0', action '1' -> 'a1', label 'deadlock' -> "
        f"'deadlock_' (names the format cannot hold; the mapping is in the header comment of {tmp_path / 'x.prism'})"
    ]
