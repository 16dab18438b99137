"""Small promises kept by every command: ``show`` prints the path it wrote, ``--json`` is one line,
abstraction files are recognised by their content whatever their name."""

from __future__ import annotations

import json
import shutil

import pytest

from bmdp_mc.abstraction import build
from bmdp_mc.cli import main

CORRIDOR = "models/workspaces/corridor.json"


@pytest.fixture(scope="module")
def abstraction_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("abs") / "corridor.npz"
    build(CORRIDOR, density=150, triangles=40, jobs=1).save(path)
    return path


def test_show_prints_the_path_it_wrote(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["show", CORRIDOR, "-o", str(tmp_path / "map"), "--triangles", "40"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.split() == ["wrote", str(tmp_path / "map.png")]
    assert (tmp_path / "map.png").read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "map").exists()
    assert main(["show", CORRIDOR, "-o", str(tmp_path / "map.svg"), "--triangles", "40"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].split() == ["wrote", str(tmp_path / "map.svg")]
    assert "<svg" in (tmp_path / "map.svg").read_text()


def test_show_refuses_an_unknown_image_format_before_any_work(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["show", CORRIDOR, "-o", str(tmp_path / "map.xyz")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1
    assert "map.xyz" in captured.err and "unsupported image format" in captured.err


def test_dfa_json_is_one_line(capsys):
    assert main(["dfa", "(!p9 U (p1|p3)) & F p9", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and json.loads(out)["states"] == 4


def test_plan_and_simulate_json_are_one_line(abstraction_file, tmp_path, capsys):
    policy = tmp_path / "p.npz"
    assert main(["plan", str(abstraction_file), "--spec", "F goal", "-o", str(policy), "--json"]) == 0
    assert capsys.readouterr().out.count("\n") == 1
    assert main(["simulate", str(abstraction_file), str(policy), "--runs", "2", "--max-time", "5", "--json"]) == 0
    assert capsys.readouterr().out.count("\n") == 1


def test_export_recognises_an_abstraction_file_by_content(abstraction_file, tmp_path, capsys):
    renamed = tmp_path / "corridor.abs"
    shutil.copy(abstraction_file, renamed)
    assert main(["export", str(abstraction_file), "--format", "drn", "-o", str(tmp_path / "a.drn")]) == 0
    assert main(["export", str(renamed), "--format", "drn", "-o", str(tmp_path / "b.drn")]) == 0
    capsys.readouterr()
    assert (tmp_path / "a.drn").read_text() == (tmp_path / "b.drn").read_text()
    # plan reads it too
    assert main(["plan", str(renamed), "--spec", "F goal", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["spec"] == "F goal"


def test_export_names_a_policy_file_given_as_source(abstraction_file, tmp_path, capsys):
    policy = tmp_path / "policy.bin"
    assert main(["plan", str(abstraction_file), "--spec", "F goal", "-o", str(policy)]) == 0
    capsys.readouterr()
    assert main(["export", str(policy), "--format", "drn", "-o", str(tmp_path / "p.drn")]) == 2
    err = capsys.readouterr().err
    assert "policy file, not an abstraction or model file" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p.drn").exists()


def test_npz_format_of_other_files(tmp_path):
    import numpy as np

    from bmdp_mc.npzfile import archive_format

    plain = tmp_path / "plain.npz"
    np.savez(plain, x=np.arange(3))
    text = tmp_path / "t.prism"
    text.write_text("mdp\n")
    assert archive_format(plain) is None and archive_format(text) is None
    assert archive_format(tmp_path / "missing") is None
