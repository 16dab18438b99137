"""Exports of other people's interval models load in Storm and PRISM with the values of the source.

Set ``BMDP_MC_EXTERNAL_MODELS`` to folders (``os.pathsep``-separated) of model files, e.g. a checkout of
Storm's ``resources/examples/testfiles/imdp`` and ``idtmc``; without it the tests are skipped (the models
are not part of this repository). Every ``.drn``, ``.prism``, ``.nm``, ``.pm`` file is exported in the
PRISM-language, explicit, DRN and UMB formats; for every label of the source, ``Pmax=? [F label]`` (both
resolutions; ``F<=50`` when the model has zero lower bounds) must be Storm's value on the source within
1e-6 relative: Storm's on the PRISM-language, DRN and UMB exports, PRISM 4.8.1's on the PRISM-language and
explicit ones (graph-preserving models, PRISM refuses zero lower bounds). Renamed labels are checked
under their written names.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
from pathlib import Path

import pytest

import bmdp_mc
from bmdp_mc.cli import main
from bmdp_mc.io import legal_names

from test_export_prism_tool import PRISM

#: Values of the undefined constants of known external models (others with undefined constants are skipped).
CONSTANTS = {"coin2.prism": {"K": 2, "bias1": 0.1}, "robot.prism": {"delta": 0.1}}
SUFFIX = {"prism": ".prism", "explicit": ".tra", "drn": ".drn", "umb": ".umb"}
REL = 1e-6


def external_models() -> list[Path]:
    folders = [Path(p) for p in os.environ.get("BMDP_MC_EXTERNAL_MODELS", "").split(os.pathsep) if p]
    return sorted(f for folder in folders for f in folder.rglob("*") if f.suffix in (".drn", ".prism", ".nm", ".pm"))


MODELS = external_models()
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not MODELS, reason="BMDP_MC_EXTERNAL_MODELS not set")]


def close(got: float, want: float) -> bool:
    return abs(got - want) <= REL * abs(want) or got == want


@pytest.mark.parametrize("source", MODELS, ids=lambda p: f"{p.parent.name}/{p.name}")
@pytest.mark.parametrize("fmt", list(SUFFIX))
def test_external_model_export(tmp_path, source, fmt):
    constants = CONSTANTS.get(source.name, {})
    try:
        model = bmdp_mc.checking.load_model(source, constants)
    except bmdp_mc.errors.BmdpError as exc:
        pytest.skip(f"the source does not load: {exc}")
    out = tmp_path / f"m{SUFFIX[fmt]}"
    argv = ["export", str(source), "-f", fmt, "-o", str(out)]
    if constants:
        argv += ["--const", ",".join(f"{k}={v}" for k, v in constants.items())]
    logging.disable(logging.WARNING)
    try:
        assert main(argv) == 0
    finally:
        logging.disable(logging.NOTSET)
    _, _, renaming = legal_names(model, fmt)
    labels = [k for k, v in model.labels.items() if k != "init" and v.any()]
    graph_preserving = bool((model.lower > 0).all())
    bound = "" if graph_preserving else "<=50"
    for label in labels:
        written = renaming.labels.get(label, label)
        want = bmdp_mc.check(model, f'Pmax=? [F{bound} "{label}"]', engine="storm")
        if fmt != "explicit":
            got = bmdp_mc.check(out, f'Pmax=? [F{bound} "{written}"]', engine="storm")
            assert close(got.lower, want.lower) and close(got.upper, want.upper), (label, got.lower, want.lower)
        if fmt in ("prism", "explicit") and graph_preserving and PRISM is not None:
            lower, upper = prism_reachability(out, fmt, written, tmp_path)
            assert close(lower, want.lower) and close(upper, want.upper), (label, lower, want.lower, upper, want.upper)


def prism_reachability(out: Path, fmt: str, label: str, tmp_path: Path) -> tuple[float, float]:
    props = tmp_path / "q.props"
    props.write_text(f'Pmaxmin=? [ F "{label}" ]\nPmaxmax=? [ F "{label}" ]\n')
    args = [str(out)] if fmt == "prism" else ["-importmodel", f"{out.with_suffix('')}.tra,lab,sta"]
    run = subprocess.run([PRISM, *args, str(props), "-epsilon", "1e-12", "-maxiters", "10000000"],
                         capture_output=True, text=True, timeout=600)
    results = [float(x) for x in re.findall(r"^Result: (\S+)", run.stdout, flags=re.M)]
    assert len(results) == 2, run.stdout[-2000:]
    return results[0], results[1]
