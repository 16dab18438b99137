"""What ``bmdp-mc run`` prints (the aligned table, one stage line each with its time, where it wrote
everything; ``--json`` on one line), the progress lines (only on a terminal, with an ETA), and the
bundled warehouse (the default workspace from any directory)."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import bmdp_mc.progress as progress
from bmdp_mc.bundled import bundled_path
from bmdp_mc.cli import main
from bmdp_mc.workspace import load_workspace

ROOT = Path(__file__).resolve().parents[1]
CORRIDOR = "models/workspaces/corridor.json"
SPECS = {"reach": "F goal"}
ARGS = ["--workspace", CORRIDOR, "--runs", "3", "--density", "200", "--triangles", "40", "--jobs", "1"]


@pytest.fixture
def corridor_specs(monkeypatch):
    pytest.importorskip("matplotlib")
    import bmdp_mc.experiment as mj

    monkeypatch.setattr(mj, "SPECS", SPECS)  # the corridor has no warehouse regions


def test_run_prints_an_aligned_table_stage_lines_and_where_it_wrote(corridor_specs, tmp_path, capsys):
    assert main(["run", *ARGS, "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    lines = captured.out.rstrip("\n").splitlines()
    header, rule, row = lines[:3]
    assert header.split()[:2] == ["method", "task"] and set(rule) <= {"-", " "}
    # aligned: every column of the rule starts where the header's and the row's cells start or end
    starts = [m.start() for m in re.finditer(r"-+", rule)]
    assert len(starts) == 9
    for s in starts[:2]:
        assert header[s] != " " and row[s] != " "
    cells = re.split(r"\s{2,}", row.strip())
    assert cells[:2] == ["bmdp", "reach"]
    assert re.fullmatch(r"\d+\.\d\d s", cells[2]) and re.fullmatch(r"\d+\.\d{4} s", cells[3])  # units
    assert cells[4] == "3" and re.fullmatch(r"\[\d\.\d{3}, \d\.\d{3}\]", cells[6])
    assert re.fullmatch(r"\[[0-9.e+-]+, [0-9.e+-]+\]", cells[7])  # [lower, upper], no dict
    assert "{" not in captured.out and "'lower'" not in captured.out
    assert lines[-1].startswith(f"wrote {tmp_path / 'report.html'}") and str(tmp_path) in lines[-1]
    stages = [line for line in captured.err.splitlines() if re.match(r"^\S.{21} +\d+\.\d{3} s", line)]
    assert [line[:22].strip() for line in stages] == ["abstraction", "warm-up", "reach plan", "reach simulate",
                                                      "reach figures"]
    assert "\r" not in captured.err  # not a terminal: no progress lines
    saved = json.loads((tmp_path / "results.json").read_text())
    assert [s["name"] for s in saved["stages"]] == [line[:22].strip() for line in stages]
    assert saved["command"][:2] == ["bmdp-mc", "run"] and "--workspace" in saved["command"]


def test_run_json_is_one_line_and_svg_figures_are_in_the_report(corridor_specs, tmp_path, capsys):
    from test_report import parse

    assert main(["run", *ARGS, "--out", str(tmp_path), "--format", "svg", "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.endswith("\n")
    rows = json.loads(out)["rows"]
    assert rows == json.loads((tmp_path / "results.json").read_text())["rows"]
    for key in ("method", "spec", "abstraction_seconds", "policy_seconds", "success_rate", "lower", "upper",
                "ci95", "runs", "figures"):
        assert key in rows[0]
    figures = rows[0]["figures"]
    assert sorted(figures.values()) == ["reach_route.svg", "reach_trajectories.svg", "reach_values.svg"]
    page = parse(tmp_path / "report.html")
    assert sorted(img["src"] for img in page.images) == sorted(figures.values())
    for name in figures.values():
        assert (tmp_path / name).read_text().lstrip().startswith("<?xml")
    with pytest.raises(SystemExit) as exc:  # a usage error: argparse's exit 2
        main(["run", *ARGS, "--out", str(tmp_path), "--format", "gif"])
    assert exc.value.code == 2


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_shows_counts_elapsed_and_eta():
    stream = _Terminal()
    report = progress.progress_bar("abstract", stream=stream)
    report(1, 4)
    report(4, 4)
    text = stream.getvalue()
    assert "abstract [" in text and "1/4 batches" in text and "ETA" in text
    assert text.endswith("\n") and "4/4 batches" in text


def test_activity_draws_only_on_a_terminal_and_after_the_delay(monkeypatch):
    import time

    monkeypatch.setattr(progress, "DELAY", 0.0)
    monkeypatch.setattr(progress, "TICK", 0.01)
    tty = _Terminal()
    with progress.activity("simulate", expected=10.0, stream=tty):
        time.sleep(0.1)
    assert "simulate [" in tty.getvalue() and "ETA" in tty.getvalue()
    assert tty.getvalue().endswith("\r\033[K")  # erased at the end
    plain = io.StringIO()
    with progress.activity("simulate", expected=10.0, stream=plain):
        time.sleep(0.1)
    assert plain.getvalue() == ""
    monkeypatch.setattr(progress, "DELAY", 60.0)
    quick = _Terminal()
    with progress.activity("quick", stream=quick):
        time.sleep(0.1)
    assert quick.getvalue() == ""


def test_format_duration():
    assert [progress.format_duration(s) for s in (0.4, 42, 185, 3720)] == ["0 s", "42 s", "3 min 05 s", "1 h 02 min"]


def test_bundled_warehouse_is_the_repositorys_and_is_the_default(tmp_path, monkeypatch):
    from bmdp_mc.experiment import DEFAULT_WORKSPACE

    path = bundled_path("warehouse.json")
    assert path.is_file() and path.read_bytes() == (ROOT / "models" / "warehouse.json").read_bytes()
    monkeypatch.chdir(tmp_path)  # any directory
    assert load_workspace(DEFAULT_WORKSPACE).name == "warehouse"
    from bmdp_mc.cli import build_parser

    args = build_parser().parse_args(["run"])
    assert args.workspace is None  # resolved to the bundled file by the command


def test_default_workspace_from_another_directory_in_a_fresh_process(tmp_path):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    code = "from bmdp_mc.experiment import DEFAULT_WORKSPACE as W; from bmdp_mc.workspace import load_workspace as L; " \
           "print(L(W).name, W.is_absolute())"
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["warehouse", "True"]


def test_package_build_ships_the_warehouse(tmp_path):
    """The package data as setuptools builds it (``build_py``, what a wheel holds) from a copy of the
    source tree: bmdp_mc/models/warehouse.json, byte for byte, beside the grammars."""
    import shutil

    pytest.importorskip("setuptools")
    src = tmp_path / "src"
    for name in ("bmdp_mc", "grammars", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    lib = tmp_path / "lib"
    done = subprocess.run([sys.executable, "-c", "from setuptools import setup; "
                           f"setup(script_args=['-q', 'build_py', '--build-lib', {str(lib)!r}])"],
                          cwd=src, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (lib / "bmdp_mc/models/warehouse.json").read_bytes() == (ROOT / "models/warehouse.json").read_bytes()
    assert (lib / "bmdp_mc/grammars/cosafe_ltl.lark").is_file()
    assert sorted(p.name for p in (lib / "bmdp_mc/models").iterdir() if p.suffix != ".py") == ["warehouse.json"]


def test_summary_of_baseline_rows_and_probabilities_never_rounded_to_0_or_1(tmp_path):
    from bmdp_mc.experiment import format_probability, format_summary
    from bmdp_mc.methods import Row
    from bmdp_mc.report import render_report

    rows = [
        Row("bmdp", "phiG", 10.0, 0.05, 1.0, 3.98e-41, 1.0,
            extra={"runs": 1000, "ci95": [0.9962, 1.0], "optimistic": {"lower": 0.0, "upper": 1.0}}),
        Row("smr", "phiG", 58.8, 34.0, 0.931, 0.99999999987, 0.99999999987, extra={"runs": 1000, "ci95": [0.91, 0.95]}),
        Row("imdp", "phiG", None, 60.07, 1.0, None, None, extra={"runs": 1000, "ci95": [0.9962, 1.0]}),
    ]
    lines = format_summary(rows).splitlines()
    table = lines[:5]
    assert len({len(line.rstrip()) for line in table[:2]}) == 1  # header as wide as its rule
    starts = [m.start() for m in re.finditer(r"-+", table[1])]
    for line in table[2:]:
        cells = re.split(r"\s{2,}", line.strip())
        assert len(cells) == 9 and line.index(cells[1]) == starts[1]
    smr = re.split(r"\s{2,}", table[3].strip())
    assert smr[7] == "[0.9999999999, 0.9999999999]" and smr[8] == "-"  # not "[1, 1]"
    imdp = re.split(r"\s{2,}", table[4].strip())
    assert imdp[2] == "-" and imdp[7] == "-" and imdp[8] == "-"
    assert [format_probability(v) for v in (0.0, 1.0, 0.97312, 3.98e-41, 0.99999, 1e-4)] == \
        ["0", "1", "0.9731", "3.98e-41", "0.99999", "0.0001"]
    for v in (1 - 1e-12, 1 - 2 ** -52, 0.9995, 0.00100001):
        assert 0.0 < float(format_probability(v)) < 1.0
    page = render_report(tmp_path, {"rows": [r.to_json() for r in rows], "specs": {"phiG": "F p9"}})
    assert "<img" not in page and "[0.9999999999, 0.9999999999]" in page
