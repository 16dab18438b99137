"""The checks of PRISM-language and DRN text made before Storm reads them (bmdp_mc.io.prescan)."""

from __future__ import annotations

from pathlib import Path

import pytest

from bmdp_mc.errors import ModelLoadError
from bmdp_mc.io.prescan import check_drn_text, check_prism_text

EXAMPLES = Path(__file__).resolve().parents[1] / "models" / "examples"

PRISM = """mdp
const int K = 2;
const double h = 1/K;      // 0.5
const double z = K - 2;    // 0
formula half = h;
module m
  s : [0..3] init 0;
  [a] s<3 -> [0.2, 0.8]:(s'=s+1) + [EXPR]:(s'=0);
  [b] s=3 -> 1:(s'=3);
endmodule
"""


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.prism")), ids=lambda p: p.name)
def test_bundled_prism_models_pass(path):
    check_prism_text(path.read_text(), str(path))


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.drn")), ids=lambda p: p.name)
def test_bundled_drn_models_pass(path):
    check_drn_text(path.read_text(), str(path))


@pytest.mark.parametrize("expr", ["0.2, h", "h/2, 0.8", "0.2, half", "s/3, 0.8", "1/(s+1), 1", "0.2, 1/(s-s)",
                                  "0.2, max(h, 0.3)", "0.2, pow(h, 2)"])
def test_accepted(expr):
    check_prism_text(PRISM.replace("EXPR", expr), "m.prism")


@pytest.mark.parametrize("expr, message", [
    ("0.2, 1/z", "line 8, column 43: division by zero"),
    ("0.2, h/(K-2)", "division by zero"),
    ("0.2, 1/(h-half)", "division by zero"),
    ("0.2, mod(K, z)", "mod(..., 0)"),
    ("0.2, K", "interval bound 2.0 is not a probability"),
    ("-h, 0.8", "interval bound -0.5 is not a probability"),
])
def test_refused(expr, message):
    with pytest.raises(ModelLoadError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        check_prism_text(PRISM.replace("EXPR", expr), "m.prism")


def test_given_constants_count():
    text = PRISM.replace("const double z = K - 2;", "const double z;").replace("EXPR", "0.2, h/z")
    check_prism_text(text, "m.prism")  # z unknown: Storm does not fold it
    check_prism_text(text, "m.prism", {"z": 1})
    with pytest.raises(ModelLoadError, match="division by zero"):
        check_prism_text(text, "m.prism", {"z": 0})


DRN = """@type: MDP
@value_type: double-interval
@model
state 0 init
\taction a
\t\t0 : [VALUE]
\t\t1 : [0.5, 1]
state 1
\taction a
\t\t1 : [1, 1]
"""


@pytest.mark.parametrize("value", ["0, 0.5", "1/4, 1/2", ".25, 5e-1", "0.0, 1.0"])
def test_drn_accepted(value):
    check_drn_text(DRN.replace("VALUE", value), "m.drn")


@pytest.mark.parametrize("value, message", [("0, inf", "'inf'"), ("nan, 0.5", "'nan'"), ("0, 1/0", "'1/0'"),
                                            ("0.6, 0.5", "lower bound > upper bound"), ("0, 1.5", "'1.5'"),
                                            ("-0.1, 0.5", "'-0.1'"), ("0, x", "'x'")])
def test_drn_refused(value, message):
    with pytest.raises(ModelLoadError, match=f"m.drn: line 6: .*{message}"):
        check_drn_text(DRN.replace("VALUE", value), "m.drn")


def test_drn_needs_an_initial_state_and_ignores_parametric_values():
    with pytest.raises(ModelLoadError, match="no initial state"):
        check_drn_text(DRN.replace("VALUE", "0, 0.5").replace("state 0 init", "state 0"), "m.drn")
    check_drn_text(DRN.replace("double-interval", "parametric").replace("VALUE", "p, 1-p"), "m.drn")
