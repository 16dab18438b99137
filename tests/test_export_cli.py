"""``bmdp-mc export``: model files and abstraction files as sources, ``--spec`` products, errors; and the
warehouse phiG product exported as DRN and UMB gives in Storm the values ``bmdp_mc.check`` gives."""

import json
import tarfile
from pathlib import Path

import numpy as np
import pytest

import bmdp_mc
from bmdp_mc.abstraction import build
from bmdp_mc.cli import main
from bmdp_mc.io import read_bmdp_tool, read_explicit
from bmdp_mc.io.stormpy_models import read_drn, read_prism, read_umb
from bmdp_mc.product import product_for_formula

PHI_G = "(!p9 U (p1 | p3)) & (!p9 U (p2 | p4)) & (!p9 U (p5 | p6 | p7 | p8)) & F p9"
ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = str(ROOT / "models/examples/robot_grid.prism")


@pytest.fixture(scope="module")
def warehouse(tmp_path_factory):
    """A coarse warehouse abstraction (200 triangles, as in the regression suite) saved to a file."""
    path = tmp_path_factory.mktemp("wh") / "warehouse.npz"
    build(ROOT / "models/warehouse.json", density=30, triangles=200, jobs=1).save(path)
    return path


def same_arrays(a, b) -> bool:
    return all(
        getattr(a, k).tobytes() == getattr(b, k).tobytes()
        for k in ("choice_offsets", "branch_offsets", "successors", "lower", "upper")
    )


@pytest.mark.parametrize("fmt, out, reader", [
    ("prism", "m.prism", read_prism), ("explicit", "m", read_explicit), ("drn", "m.drn", read_drn),
    ("umb", "m.umb", read_umb), ("bmdp-tool", "m.txt", read_bmdp_tool),
])
def test_model_file_to_every_format(tmp_path, capsys, fmt, out, reader):
    assert main(["export", EXAMPLE, "--format", fmt, "-o", str(tmp_path / out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    source = bmdp_mc.checking.load_model(EXAMPLE)
    assert printed[0].startswith(f"exported {source.num_states} states")
    files = [line.strip() for line in printed[1:]]
    assert files and all(Path(f).exists() for f in files)
    loaded = reader(tmp_path / (out + ".tra" if fmt == "explicit" else out))
    want = bmdp_mc.check(source, 'Pmax=? [F "goal"]')
    got = bmdp_mc.check(loaded, 'Pmax=? [F "goal"]')
    assert (got.lower, got.upper) == pytest.approx((want.lower, want.upper), abs=1e-9)


def test_abstraction_file_as_source(tmp_path, warehouse):
    imdp = bmdp_mc.abstraction.load(warehouse).imdp
    assert main(["export", str(warehouse), "-f", "drn", "-o", str(tmp_path / "a.drn")]) == 0
    loaded = read_drn(tmp_path / "a.drn")
    assert same_arrays(loaded, imdp)
    assert {k for k in loaded.labels if loaded.labels[k].any()} - {"init"} == {k for k in imdp.labels if imdp.labels[k].any()}
    assert loaded.labels["failure"].tolist() == imdp.labels["failure"].tolist()


def test_spec_exports_the_product(tmp_path, warehouse):
    product = product_for_formula(bmdp_mc.abstraction.load(warehouse).imdp, PHI_G).imdp
    assert main(["export", str(warehouse), "-f", "umb", "-o", str(tmp_path / "p.umb"), "--spec", PHI_G]) == 0
    loaded = read_umb(tmp_path / "p.umb")
    assert same_arrays(loaded, product)
    assert loaded.labels["accept"].tolist() == product.labels["accept"].tolist()
    assert main(["export", str(warehouse), "-f", "bmdp-tool", "-o", str(tmp_path / "p.txt"), "--spec", PHI_G]) == 0
    terminal = read_bmdp_tool(tmp_path / "p.txt", terminal_label="accept").labels["accept"]
    assert terminal.tolist() == product.labels["accept"].tolist()  # terminal states = accepting states


def test_spec_on_a_storm_model_drops_its_builtin_labels(tmp_path):
    assert main(["export", EXAMPLE, "-f", "drn", "-o", str(tmp_path / "p.drn"), "--spec", "F goal"]) == 0
    loaded = read_drn(tmp_path / "p.drn")
    assert np.flatnonzero(loaded.labels["init"]).tolist() == [loaded.initial]
    assert loaded.labels["accept"].any()


@pytest.mark.parametrize("argv, message", [
    (["export", "nope.xyz", "-f", "drn", "-o", "x.drn"], "unsupported format"),
    (["export", EXAMPLE, "-f", "drn", "-o", "x.drn", "--pad-actions"], "bmdp-tool format only"),
    (["export", EXAMPLE, "-f", "bmdp-tool", "-o", "x.txt", "--terminal-label", "nope"], "terminal label 'nope'"),
    (["export", EXAMPLE, "-f", "drn", "-o", "x.drn", "--spec", "F nowhere"], "nowhere"),
])
def test_errors_are_one_line(tmp_path, capsys, monkeypatch, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bmdp-mc export: error:") and message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("bad", ["0", "-1", "2", "x"])
def test_epsilon_option_is_checked(capsys, bad):
    with pytest.raises(SystemExit) as exc:
        main(["export", EXAMPLE, "-f", "drn", "-o", "x.drn", "--epsilon", bad])
    assert exc.value.code == 2 and "--epsilon" in capsys.readouterr().err


# ---------------------------------------------------------------------- the warehouse phiG product
@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["drn", "umb"])
def test_warehouse_product_in_storm(tmp_path, warehouse, fmt):
    """As computed: the file holds the product bit for bit, and Storm's cross-check (F<=k, zero lower
    bounds) agrees with check on it. With epsilon: Storm's unbounded ROBUST/COOPERATIVE values on the file
    equal the native values on the same file."""
    prop = 'Pmax=? [F "accept"]'
    product = product_for_formula(bmdp_mc.abstraction.load(warehouse).imdp, PHI_G).imdp
    plain = tmp_path / f"plain.{fmt}"
    assert main(["export", str(warehouse), "-f", fmt, "-o", str(plain), "--spec", PHI_G]) == 0
    assert same_arrays(bmdp_mc.checking.load_model(plain), product)  # so check gives the product's numbers
    both = bmdp_mc.check(plain, prop, engine="both")
    assert both.agrees is True

    raised = tmp_path / f"raised.{fmt}"
    assert main(["export", str(warehouse), "-f", fmt, "-o", str(raised), "--spec", PHI_G, "--epsilon", "1e-7"]) == 0
    storm = _storm_values(raised, fmt)
    on_file = bmdp_mc.check(raised, prop)
    assert storm == pytest.approx((on_file.lower, on_file.upper), abs=1e-6)
    assert 0.0 < on_file.lower < on_file.upper


def _storm_values(path, fmt) -> tuple[float, float]:
    """Pmax=? [F "accept"] at the initial state, ROBUST and COOPERATIVE, with stormpy alone."""
    import stormpy

    if fmt == "drn":
        model = stormpy.build_model_from_drn[stormpy.Interval](str(path), options=stormpy.io.DirectEncodingParserOptions())
    else:
        model = stormpy.build_model_from_umb(str(path), options=stormpy.io.UmbImportOptions())
    env = stormpy.Environment()
    env.solver().min_max().precision = stormpy.Rational("1e-10")
    env.solver().min_max().relative_termination_criterion = False
    formula = stormpy.parse_properties('Pmax=? [F "accept"]')[0]
    s0 = model.initial_states[0]
    out = []
    for mode in (stormpy.UncertaintyResolutionMode.ROBUST, stormpy.UncertaintyResolutionMode.COOPERATIVE):
        result = stormpy.model_checking(model, formula, uncertainty_resolution_mode=mode, environment=env)
        out.append(result.get_value(s0) if hasattr(result, "get_value") else result.at(s0))
    return tuple(out)


def test_umb_index_is_what_storm_writes(tmp_path):
    """Our index.json carries the keys of Storm's own export of the same model."""
    import stormpy

    ours = tmp_path / "ours.umb"
    bmdp_mc.export(bmdp_mc.checking.load_model(EXAMPLE), ours, "umb")
    theirs = tmp_path / "theirs.umb"
    program = stormpy.parse_prism_program(EXAMPLE)
    options = stormpy.BuilderOptions()
    options.set_build_choice_labels()
    options.set_build_all_labels()
    model = stormpy.build_model[stormpy.Interval](program, options=options)
    export_options = stormpy.io.UmbExportOptions()
    export_options.allow_choice_labeling_as_actions = True
    stormpy.io.export_to_umb(model, theirs, options=export_options)
    with tarfile.open(ours) as a, tarfile.open(theirs) as b:
        mine = json.load(a.extractfile("index.json"))["transition-system"]
        storm = json.load(b.extractfile("index.json"))["transition-system"]
        files_b = {m.name for m in b.getmembers() if m.isfile()}
        files_a = {m.name for m in a.getmembers() if m.isfile()}
    assert mine == storm
    # Storm also writes its empty built-in "deadlock" label and the PRISM variable valuations
    assert files_b - files_a <= {"annotations/aps/deadlock/states/values.bin", "valuations/states/valuations.bin"}


# ---------------------------------------------------------------------- --const, overwriting, atomic output
COIN = str(ROOT / "models/examples/interval_coin.prism")


def test_const_defines_undefined_constants(tmp_path, capsys):
    """The coin model needs K; exported with --const K=2 it has the hand-worked values 81/202 and 121/202."""
    assert main(["export", COIN, "-f", "drn", "-o", str(tmp_path / "c.drn")]) == 2
    assert "undefined constant K" in capsys.readouterr().err
    assert main(["export", COIN, "-f", "drn", "-o", str(tmp_path / "c.drn"), "--const", "K=2"]) == 0
    result = bmdp_mc.check(tmp_path / "c.drn", 'Pmax=? [F "heads"]', engine="both")
    assert result.agrees is True
    assert (result.lower, result.upper) == pytest.approx((81 / 202, 121 / 202), rel=2e-6)
    assert read_drn(tmp_path / "c.drn").num_states == 5
    assert main(["export", COIN, "-f", "drn", "-o", str(tmp_path / "c3.drn"), "--const", "K=3"]) == 0
    assert read_drn(tmp_path / "c3.drn").num_states == 7


@pytest.mark.parametrize("const, message", [
    ("K=2,Z=1", "constant 'Z' given with --const is not a constant of the model"),
    ("K=x", "bad value 'x' of constant 'K'"),
    ("K", "bad constant definition 'K'"),
])
def test_const_errors(tmp_path, capsys, const, message):
    out = tmp_path / "c.drn"
    assert main(["export", COIN, "-f", "drn", "-o", str(out), "--const", const]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1 and not out.exists()


def test_const_of_a_defined_constant_or_a_non_prism_source(tmp_path, capsys):
    chain = str(ROOT / "models/examples/interval_chain.prism")  # const double w = 0.1;
    assert main(["export", chain, "-f", "drn", "-o", str(tmp_path / "a.drn"), "--const", "w=0.2"]) == 2
    assert "constant 'w' is defined in the model; --const sets only undefined" in capsys.readouterr().err
    drn = str(ROOT / "models/examples/zero_lower_bound.drn")
    assert main(["export", drn, "-f", "umb", "-o", str(tmp_path / "a.umb"), "--const", "K=2"]) == 2
    assert "--const applies to PRISM-language models" in capsys.readouterr().err


@pytest.mark.parametrize("fmt, out", [("drn", "m.drn"), ("explicit", "m"), ("explicit", "other.tra")])
def test_output_equal_to_input_is_refused(tmp_path, capsys, fmt, out):
    """Also through another name of the same file, and for the .lab/.sta files beside an explicit source."""
    bmdp_mc.export(bmdp_mc.checking.load_model(EXAMPLE), tmp_path / "m.drn", "drn")
    bmdp_mc.export(bmdp_mc.checking.load_model(EXAMPLE), tmp_path / "m", "explicit")
    source = tmp_path / ("m.drn" if fmt == "drn" else "m.tra")
    if out == "other.tra":  # other.lab is a link to the source's m.lab
        (tmp_path / "other.lab").symlink_to(tmp_path / "m.lab")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert main(["export", str(source), "-f", fmt, "-o", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err
    assert "is the input" in err and len(err.splitlines()) == 1
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing written, nothing destroyed


def test_outputs_are_written_atomically(tmp_path, monkeypatch):
    """Written beside the target and renamed into place: a failed write leaves the old files as they were
    and no temporary file behind."""
    import os

    model = bmdp_mc.checking.load_model(EXAMPLE)
    bmdp_mc.export(model, tmp_path / "m", "explicit")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert sorted(before) == ["m.lab", "m.sta", "m.tra"]
    renamed = []

    def failing_replace(src, dst):
        renamed.append((src, dst))
        assert Path(src).parent == Path(dst).parent and Path(src).exists()
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError):
        bmdp_mc.export(model.with_labels({"goal": ~model.labels["goal"]}), tmp_path / "m", "explicit")
    assert len(renamed) == 1 and Path(renamed[0][1]) == tmp_path / "m.tra"
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    monkeypatch.undo()
    for fmt, name in (("prism", "m.prism"), ("drn", "m.drn"), ("umb", "m.umb"), ("bmdp-tool", "m.txt")):
        bmdp_mc.export(model, tmp_path / name, fmt)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.drn", "m.lab", "m.prism", "m.sta", "m.tra", "m.txt", "m.umb"]
    assert oct((tmp_path / "m.drn").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_streamed_umb_output_is_atomic(tmp_path, monkeypatch):
    """The UMB archive is streamed into a temporary file: a failure leaves the old archive and no temporary."""
    import tarfile as tarfile_module

    model = bmdp_mc.checking.load_model(EXAMPLE)
    bmdp_mc.export(model, tmp_path / "m.umb", "umb")
    before = (tmp_path / "m.umb").read_bytes()

    def broken_addfile(self, info, fileobj=None):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(tarfile_module.TarFile, "addfile", broken_addfile)
    with pytest.raises(OSError):
        bmdp_mc.export(model.with_labels({"goal": ~model.labels["goal"]}), tmp_path / "m.umb", "umb")
    assert [p.name for p in tmp_path.iterdir()] == ["m.umb"] and (tmp_path / "m.umb").read_bytes() == before
