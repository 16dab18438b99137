"""PRISM 4.8.1 itself loads our PRISM-language and explicit (``-importmodel m.tra,lab,sta``) exports and gives
the values ``bmdp_mc.check`` gives: Pmaxmin/Pmaxmax/Pminmin/Pminmax of reachability, on graph-preserving
models (PRISM refuses lower bounds of 0) and on ``--epsilon`` exports, including renamed actions and labels.

PRISM is found through ``$BMDP_MC_PRISM``, ``prism`` on the ``PATH``, or ``shared/tools/prism-*/bin/prism``
in a folder above the repository; without it or Java the tests are skipped.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

import bmdp_mc
from bmdp_mc.cli import main
from bmdp_mc.io import export
from bmdp_mc.solvers._random import random_imdp

from test_export_names import NUMERIC_DRN

ROOT = Path(__file__).resolve().parents[1]
#: PRISM's spellings of (our query, bound): Pmax lower is nature minimising, i.e. Pmaxmin, and so on.
SPELLINGS = (("Pmax", "lower", "Pmaxmin"), ("Pmax", "upper", "Pmaxmax"), ("Pmin", "lower", "Pminmin"),
             ("Pmin", "upper", "Pminmax"))
#: Native values are certified to 1e-6 relative at worst; PRISM runs with -epsilon 1e-12 (relative).
REL = 2e-6


def find_prism() -> str | None:
    """The PRISM executable, if there is one and Java to run it."""
    if shutil.which("java") is None:
        return None
    given = os.environ.get("BMDP_MC_PRISM") or shutil.which("prism")
    if given:
        return given
    for folder in ROOT.parents:
        found = sorted(folder.glob("shared/tools/prism-*/bin/prism"))
        if found:
            return str(found[-1])
    return None


PRISM = find_prism()
pytestmark = [pytest.mark.skipif(PRISM is None, reason="PRISM or Java not installed"),
              pytest.mark.filterwarnings("ignore")]
pytest.importorskip("stormpy")


def prism_values(model_args: list[str], labels: list[str], tmp_path: Path) -> dict[tuple[str, str, str], float]:
    """PRISM's four values of ``F label`` at the initial state per label (one PRISM run), keyed
    ``(label, query, bound)`` like :data:`SPELLINGS`."""
    keys = [(label, q, bound, spelling) for label in labels for q, bound, spelling in SPELLINGS]
    props = tmp_path / "q.props"
    props.write_text("".join(f'{spelling}=? [ F "{label}" ]\n' for label, _, _, spelling in keys))
    run = subprocess.run([PRISM, *model_args, str(props), "-epsilon", "1e-12", "-maxiters", "1000000"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    results = re.findall(r"^Result: (\S+)", run.stdout, flags=re.M)
    assert run.returncode == 0 and len(results) == len(keys), run.stdout[-2000:] + run.stderr[-2000:]
    return {key[:3]: float(v) for key, v in zip(keys, results)}


def native_values(model, labels: list[str], names: list[str] | None = None) -> dict[tuple[str, str, str], float]:
    """Native values keyed like :func:`prism_values`; ``names`` are the labels' names in the export."""
    out = {}
    for label, name in zip(labels, names or labels):
        for query in ("Pmax", "Pmin"):
            result = bmdp_mc.check(model, f'{query}=? [F "{label}"]')
            out[(name, query, "lower")], out[(name, query, "upper")] = result.lower, result.upper
    return out


def assert_same_values(prism: dict, native: dict) -> None:
    for key, want in native.items():
        assert abs(prism[key] - want) <= REL * abs(want), (key, prism[key], want)
    assert any(v > 0 for v in native.values())  # not a vacuous comparison


def prism_args(fmt: str, out: Path) -> list[str]:
    return [str(out)] if fmt == "prism" else ["-importmodel", f"{out.with_suffix('')}.tra,lab,sta"]


def exported(tmp_path: Path, fmt: str, argv: list[str]) -> Path:
    out = tmp_path / ("m.prism" if fmt == "prism" else "m.tra")
    assert main(["export", *argv, "-f", fmt, "-o", str(out)]) == 0
    return out


# ---------------------------------------------------------------------- model files
@pytest.mark.parametrize("fmt", ["prism", "explicit"])
@pytest.mark.parametrize("source, labels, const", [
    ("models/examples/robot_grid.prism", ["goal", "hazard"], None),
    ("models/examples/interval_coin.prism", ["heads", "tails"], "K=2"),
    ("models/examples/interval_chain.prism", ["done", "fail"], None),
])
def test_model_files(tmp_path, fmt, source, labels, const):
    argv = [str(ROOT / source)] + (["--const", const] if const else [])
    out = exported(tmp_path, fmt, argv)
    model = bmdp_mc.checking.load_model(ROOT / source, {"K": 2} if const else None)
    assert_same_values(prism_values(prism_args(fmt, out), labels, tmp_path), native_values(model, labels))


@pytest.mark.parametrize("fmt", ["prism", "explicit"])
def test_numeric_actions_and_deadlock_label(tmp_path, fmt):
    """Storm-style DRN: actions 0, 1 are written as a0, a1 and the label deadlock as deadlock_, which PRISM
    reads with the values of the source's deadlock (PRISM's own deadlock label is empty here)."""
    source = tmp_path / "numeric.drn"
    source.write_text(NUMERIC_DRN)
    out = exported(tmp_path, fmt, [str(source)])
    prism = prism_values(prism_args(fmt, out), ["goal", "deadlock_"], tmp_path)
    assert_same_values(prism, native_values(source, ["goal", "deadlock"], ["goal", "deadlock_"]))


@pytest.mark.parametrize("fmt", ["prism", "explicit"])
def test_random_graph_preserving_imdp(tmp_path, fmt):
    model = random_imdp(150 if fmt == "prism" else 600, seed=21, choices=3, successors=3, exits=0.05)
    out = tmp_path / ("m.prism" if fmt == "prism" else "m.tra")
    export(model, out, fmt)
    labels = ["goal", "trap"]
    assert_same_values(prism_values(prism_args(fmt, out), labels, tmp_path), native_values(model, labels))


def test_zero_lower_bounds_with_epsilon(tmp_path):
    """PRISM refuses the model as computed; the --epsilon export loads and gives the native values of the
    exported (changed) model. (A small epsilon converges slowly in PRISM's value iteration: 1 - (1 - E)^k.)"""
    source = ROOT / "models/examples/zero_lower_bound.prism"
    plain = exported(tmp_path, "explicit", [str(source)])
    props = tmp_path / "q.props"
    props.write_text('Pmaxmin=? [ F "goal" ]\n')
    refused = subprocess.run([PRISM, "-importmodel", f"{plain.with_suffix('')}.tra,lab,sta", str(props)],
                             capture_output=True, text=True, timeout=300)
    assert "lower bound of 0" in refused.stdout + refused.stderr
    for fmt in ("prism", "explicit"):
        out = tmp_path / fmt / ("m.prism" if fmt == "prism" else "m.tra")
        out.parent.mkdir()
        assert main(["export", str(source), "-f", fmt, "-o", str(out), "--epsilon", "0.01"]) == 0
        raised = bmdp_mc.checking.load_model(out) if fmt == "prism" else bmdp_mc.io.read_explicit(out)
        native = native_values(raised, ["goal"])
        assert native[("goal", "Pmax", "lower")] == pytest.approx(1.0)  # 0.3 before raising: values changed
        assert_same_values(prism_values(prism_args(fmt, out), ["goal"], out.parent), native)
