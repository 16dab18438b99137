"""The command-line examples of README and docs/, executed: every ``bmdp-mc ...`` line of a fenced block
in :data:`PAGES` is either run here (and exits as the page says, with the output the page shows where it
shows one) or listed in :data:`EXCLUDED` with the reason. A new example fails
:func:`test_every_example_is_classified` until it is added to one of the tables.

The examples run in a scratch directory holding a link to the repository's ``models/`` (the pages' paths
are relative to the repository root) and the small files the pages refer to (``model.prism``,
``bad.json``). Optional arguments written ``[--like this]`` are dropped: the example runs in its
minimal form.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from bmdp_mc.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: Pages of docs/ whose examples are not classified here (yet): written and checked separately.
UNCOVERED = {"refinement.md"}
#: The pages whose examples this test classifies: README and docs/.
PAGES = [README, *sorted(p for p in (ROOT / "docs").glob("*.md") if p.name not in UNCOVERED)]

PHI_S = "F((p1|p3) & X F((p2|p4) & X F((p5|p6|p7|p8) & X F p9)))"

#: Expected output: exactly what the page shows after the command.
SHOWN = "shown"

#: Examples not run here, with the reason.
EXCLUDED: dict[str, str] = {
    "python3 -m venv .venv && .venv/bin/pip install -e '.[test,plot]' && .venv/bin/bmdp-mc run":
        "the installation itself: .ci/run performs it from a clean clone",
    "bmdp-mc export SOURCE --format prism|explicit|drn|umb|bmdp-tool -o PATH [--spec FORMULA] [--epsilon E]":
        "a synopsis with placeholders; tests/test_export_cli.py runs every format",
    "bmdp-mc regress suite.toml --junit report.xml --jobs 2":
        "suite.toml is docs/regression.md's sketch of a manifest, not a file; tests/test_regress.py covers --junit and --jobs",
    "bmdp-mc regress suite.toml --json": "suite.toml is docs/regression.md's sketch of a manifest; tests/test_regress.py covers --json",
    "bmdp-mc regress models/regress/core.toml": "the command tests/test_regress.py::test_project_manifest_passes runs "
                                                "(with --json: every case passes, with both engines)",
    "bmdp-mc regress suite.toml --update": "suite.toml is docs/regression.md's sketch of a manifest; tests/test_regress.py covers --update",
    "bmdp-mc validate warehouse.npz [--pairs 100] [--paths 2000] [--seed 0] [--start both|entry|interior] [--dt 0.001] "
    "[--json]": "400,000 Monte Carlo paths (minutes); tests/test_abstraction.py runs validate on a small map",
    "bmdp-mc validate warehouse.npz --pairs 150 --paths 1500 --seed 3":
        "450,000 Monte Carlo paths (minutes); tests/test_abstraction.py runs validate on a small map",
    "bmdp-mc abstract models/warehouse_2x2.json -o w22.npz": "a build of about 15 minutes",
    "bmdp-mc plan w22.npz --spec \"F((p1_00|p3_00) & X F((p2_00|p4_00) & X F((p5_00|p6_00|p7_00|p8_00) & X F p9_11)))\" "
    "-o s.npz": "needs the 2 x 2 warehouse's abstraction (a build of about 15 minutes)",
    "bmdp-mc simulate w22.npz s.npz --runs 500": "needs the 2 x 2 warehouse's abstraction (a build of about 15 minutes)",
    "bmdp-mc export tiny.drn -f prism -o tiny.prism":
        "tiny.drn is one of Storm's test models, not in this repository; tests/test_export_names.py covers renaming",
    "bmdp-mc export m.drn -f drn -o m.drn": "m.drn stands for any input; tests/test_atomic.py and test_cli_errors.py "
                                            "cover an output that names an input",
    "bmdp-mc workspace warehouse --size N [--seed S] [--picks K] -o W.json": "a synopsis with placeholders; the "
                                                                              "50 m example below runs",
    "bmdp-mc abstract W.json -o W.npz --scheduler tcp://A:8786": "needs a Dask cluster; tests/test_cluster.py "
                                                                  "starts one on this machine",
    "bmdp-mc abstract W.json -o W.npz --scheduler tcp://127.0.0.1:8786": "needs a Dask scheduler and workers; "
                                                                          "tests/test_cluster.py starts them",
    "bmdp-mc run --workspace warehouse_50.json --runs 100 --out out50": "the main job on a 50 m map (about half an hour)",
    "bmdp-mc abstract models/warehouse_100.json -o w100.npz": "a build of about 4.5 minutes",
    "bmdp-mc plan w100.npz --spec \"$PHIG\" --json -o phiG.npz":
        "a plan of 12 GiB on the 100 m map's abstraction (a build of about 4.5 minutes)",
    "bmdp-mc plan w100.npz --spec \"$PHIS\" --json -o phiS.npz":
        "a plan of 6 GiB on the 100 m map's abstraction (a build of about 4.5 minutes)",
    "bmdp-mc simulate w100.npz phiG.npz --runs 100 --json": "needs the 100 m map's abstraction and phiG plan",
    "bmdp-mc simulate w100.npz phiS.npz --runs 100 --json": "needs the 100 m map's abstraction and phiS plan",
    "bmdp-mc run [--workspace JSON] [--runs 1000] [--seed 0] [--out out] [--density 750] [--triangles N]":
        "the full main job (about a minute); tests/test_run_output.py and test_mainjob.py run `run` on the corridor",
    "bmdp-mc run --with-smr": "the main job with the SMR baseline (minutes, 2 GB); tests/test_smr.py runs it on the "
                              "corridor",
    "bmdp-mc run --with-imdp [--imdp-seconds 60]": "the main job with 60 s of iMDP sampling per task; "
                                                   "tests/test_imdp_baseline.py runs it on the corridor",
    "bmdp-mc report OUT": "OUT stands for a run's output folder; tests/test_report.py covers report",
}

#: The examples run here: command -> (exit status, text its stdout or stderr must contain, or None).
CHEAP: dict[str, tuple[int, str | None]] = {
    "bmdp-mc check models/examples/zero_lower_bound.prism 'Pmax=? [F \"goal\"]' --engine both":
        (0, "lower      0.3   (nature minimises the probability)"),
    "bmdp-mc check models/examples/interval_robot.prism 'Pmaxmin=? [F<=k s=N]' --const eps=0.1,k=4": (0, None),
    "bmdp-mc check models/examples/interval_robot.prism models/examples/interval_robot.props --const eps=0.1 "
    "--engine both": (0, None),
    "bmdp-mc check models/examples/interval_robot.prism 'R{\"steps\"}min=? [F \"target\" | \"home\"]' --const eps=0.1 "
    "--engine both": (0, None),
    "bmdp-mc dfa 'F(a & X F b)'": (0, SHOWN),  # stdout exactly as the page shows it
    "bmdp-mc dfa 'F a' --json": (0, '{"states": 2, "initial": 0, "accepting": [1], "propositions": ["a"],'),
    "bmdp-mc dfa 'F a' --dot | dot -Tpdf > dfa.pdf": (0, "digraph"),  # the bmdp-mc part of the pipeline
    "bmdp-mc dfa '!(F a)'": (2, "bmdp-mc dfa: error: not syntactically co-safe: G (negated F) at column 3"),
    "bmdp-mc show bad.json": (2, SHOWN),  # stderr exactly as the page shows it
    "bmdp-mc workspace warehouse --size 50 --seed 1 -o warehouse_50.json":
        (0, "warehouse_50.json: warehouse_50_seed1, 50 x 50 m, 45 shelves"),
    "bmdp-mc check models/examples/robot_grid.prism 'Pmin=? [F \"hazard\"]'":
        (0, "(certified; precision 1e-06 relative)"),
    "bmdp-mc check models/examples/robot_grid.prism 'Pmin=? [F \"hazard\"]' --precision 1e-9":
        (0, "(certified; precision 1e-09 relative)"),
    "bmdp-mc check models/examples/robot_grid.prism 'Pmin=? [F \"hazard\"]' --precision 1e-9 --absolute":
        (0, "(certified; precision 1e-09 absolute)"),
    "bmdp-mc check models/examples/robot_grid.prism 'P>=0.05 [F \"hazard\"]'":
        (0, "satisfied  true   (value >= 0.05 at the initial state; 10 of 15 states satisfy it)"),
    "bmdp-mc show models/workspaces/corridor.json -o corridor.png": (0, SHOWN),  # stdout exactly as shown
    "bmdp-mc dfa 'F a & F b'": (0, "reads as (F a) & (F b) in bmdp_mc but as F (a & (F b)) in Storm"),
    "bmdp-mc export models/examples/robot_grid.prism --format drn -o robot_grid.drn":
        (0, "exported 15 states, 35 choices, 77 transitions as drn:\n  robot_grid.drn"),
    "bmdp-mc export models/examples/interval_coin.prism --const K=2 -f drn -o coin.drn":
        (0, "exported 5 states, 5 choices, 8 transitions as drn:\n  coin.drn"),
}

#: An LTL example whose PRISM reading (the one `check` uses) differs from bmdp_mc's own.
AMBIGUOUS = ("bmdp-mc check models/examples/robot_grid.prism "
             "'Pmax=? [(!\"windy\" U \"goal\") | (F (\"safe\" & !\"windy\") & F \"goal\")]' --engine both")

#: The examples on the warehouse abstraction, run in order by one slow test.
WAREHOUSE: list[tuple[str, int, str | None]] = [
    ("bmdp-mc abstract models/warehouse.json -o warehouse.npz [--density 750] [--triangles N] [--directions 8|16] "
     "[--jobs J]", 0, None),
    (f"bmdp-mc plan warehouse.npz --spec '{PHI_S}' -o phiS.npz", 0, None),
    ("bmdp-mc plan warehouse.npz --spec 'F p9' --start 2,18 --json", 0, '"spec": "F p9"'),
    ("bmdp-mc simulate warehouse.npz phiS.npz --runs 1000 --seed 0 [--policy optimistic] [--max-time 1000] [--json]",
     0, "success      1000/1000"),
]

#: Files the pages' examples name that the repository does not hold.
MODEL_PRISM = """mdp
module m
  s : [0..2] init 0;
  [go] s=0 -> [0.4,0.6]:(s'=1) + [0.4,0.6]:(s'=2);
  [stay] s>0 -> 1:(s'=s);
endmodule
label "a" = s=1;
label "b" = s=2;
"""
BAD_JSON = {"name": "bad", "bounds": [0, 0, 10, 10], "obstacles": [[2, 2, 4, 4]],
            "regions": {"F": [3, 3, 5, 5]}, "start": [3, 3]}


def blocks() -> list[str]:
    """The fenced blocks of every page in :data:`PAGES`."""
    return [block for page in PAGES
            for block in re.findall(r"^```[\w-]*\n(.*?)^```", page.read_text(), re.S | re.M)]


def readme_examples() -> list[str]:
    """Every ``bmdp-mc`` command line in the pages' fenced blocks (prompt and trailing comment removed;
    lines of printed output such as ``bmdp-mc dfa: error: ...`` are not commands)."""
    commands = []
    for block in blocks():
        for line in block.splitlines():
            text = line.strip().removeprefix("$ ")
            text = re.split(r"\s{2,}#", text)[0].strip()
            if re.match(r"^bmdp-mc [\w-]+:", text):
                continue  # an error message a page prints
            if text.startswith("bmdp-mc ") or re.search(r"(^|&& )\S*bmdp-mc\b", text):
                commands.append(text)
    return commands


def readme_output(command: str) -> str:
    """The lines a page shows right after ``$ command`` in a console block (up to the next prompt or
    the end of the block)."""
    for block in blocks():
        lines = block.splitlines()
        for i, line in enumerate(lines):
            if line.strip().removeprefix("$ ") == command:
                shown = []
                for following in lines[i + 1:]:
                    if following.startswith("$ "):
                        break
                    shown.append(following)
                return "\n".join(shown).strip("\n") + "\n"
    raise AssertionError(f"no page shows the output of {command}")


def argv(command: str) -> list[str]:
    """The arguments of ``bmdp-mc`` in ``command``: optional ``[...]`` parts and any pipeline after
    the command dropped."""
    lexer = shlex.shlex(re.sub(r"\s*\[--[^\]]*\]", "", command), posix=True, punctuation_chars="|")
    lexer.whitespace_split = True
    words = list(lexer)
    words = words[: words.index("|")] if "|" in words else words
    assert words[0] == "bmdp-mc"
    return words[1:]


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    (tmp_path / "models").symlink_to(ROOT / "models", target_is_directory=True)
    (tmp_path / "model.prism").write_text(MODEL_PRISM)
    (tmp_path / "bad.json").write_text(json.dumps(BAD_JSON))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run_example(command: str, status: int, expect: str | None, capsys) -> None:
    assert main(argv(command)) == status, capsys.readouterr()
    captured = capsys.readouterr()
    if expect is SHOWN:
        shown = readme_output(command)
        assert (captured.out if status == 0 else captured.err) == shown
    elif expect is not None:
        assert expect in captured.out + captured.err


def test_every_example_is_classified():
    found = readme_examples()
    known = {*EXCLUDED, *CHEAP, AMBIGUOUS, *(c for c, _, _ in WAREHOUSE)}
    assert sorted(set(found) - known) == [], "the pages have examples this test neither runs nor excludes"
    assert sorted(known - set(found)) == [], "this test lists examples no page has any more"


@pytest.mark.parametrize("command", sorted(CHEAP))
def test_example(command, scratch, capsys):
    status, expect = CHEAP[command]
    run_example(command, status, expect, capsys)


def test_ltl_example_read_with_prisms_precedence(scratch, capsys):
    """The LTL example of docs/checking.md, read PRISM's way, prints what the page shows (up to the time line)."""
    assert main(argv(AMBIGUOUS)) == 0
    out = capsys.readouterr().out
    assert out.startswith(readme_output(AMBIGUOUS))
    assert "DFA of 4 states" in out and "agree" in out


@pytest.mark.slow
def test_warehouse_examples(scratch, capsys):
    for command, status, expect in WAREHOUSE:
        run_example(command, status, expect, capsys)
