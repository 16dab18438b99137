"""Every bad input, file, resource or usage of the CLI: exit 2, exactly one line on stderr naming the
problem, no traceback, every input file unchanged and no output left behind (issue 21).

One row per case. The rows that feed Storm inputs which used to kill the process (SIGFPE in its parser)
run in a forked child, so that a regression fails the row instead of the test run.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from bmdp_mc.abstraction import build
from bmdp_mc.cli import main
from conftest import SMALL

ROOT = Path(__file__).resolve().parents[1]
WAREHOUSE = ROOT / "models" / "warehouse.json"
CHAIN = (ROOT / "models" / "examples" / "interval_chain.prism").read_text()
DRN = (ROOT / "models" / "examples" / "zero_lower_bound.drn").read_text()
FOURTEEN = " & ".join(f"F p{i}" for i in range(1, 15))  # 16,384 states, 3**14 transitions
SEQUENCE = "F(p1 & X F(p2 & X F(p3 & X F(p4 & X F(p5 & X F(p6 & X F p7))))))"  # 8 states, few transitions


def _chain_with(bound: str, extra: str = "") -> str:
    """interval_chain.prism with the first interval replaced by ``bound`` (and ``extra`` declarations)."""
    text = CHAIN.replace("[0.5-w,0.5+w]:(s'=1)", f"{bound}:(s'=1)", 1)
    return text.replace("const double w = 0.1;", "const double w = 0.1;" + extra, 1)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("inputs")
    (d / "W.json").write_text(json.dumps(SMALL))
    far = {**SMALL, "bounds": [0, 0, 4e9, 3e9], "obstacles": [[1.5e9, 1e9, 2.5e9, 2e9]],
           "regions": {"goal": [3.2e9, 2.2e9, 3.8e9, 2.8e9]}, "start": [0.5e9, 0.5e9]}
    (d / "far.json").write_text(json.dumps(far))
    nine = {f"p{i + 1}": [(0.2 + 0.4 * i) * 1e9, 0.1e9, (0.4 + 0.4 * i) * 1e9, 0.3e9] for i in range(9)}
    (d / "far9.json").write_text(json.dumps({**far, "regions": nine}))
    (d / "chain.prism").write_text(CHAIN)
    abstraction = build(d / "W.json", density=300, jobs=1)
    abstraction.save(d / "A.npz")
    from bmdp_mc.planning import plan

    plan(abstraction, "F goal").save(d / "P.npz")
    (d / "zero.prism").write_text(_chain_with("[0.3, 0/0]"))
    (d / "one.prism").write_text(_chain_with("[0.3, 1/0]"))
    (d / "nan.prism").write_text(_chain_with("[0.3, 0.0/0.0]"))
    (d / "cancel.prism").write_text(_chain_with("[0.3, 1/(w-w)]"))
    (d / "mod.prism").write_text(_chain_with("[0.3, mod(3, 0)]"))
    (d / "above.prism").write_text(_chain_with("[0.3, 1.5]"))
    (d / "given.prism").write_text(_chain_with("[0.3, 1/z]", " const double z;"))
    (d / "noinit.drn").write_text(DRN.replace("state 0 init", "state 0"))
    (d / "upinf.drn").write_text(DRN.replace("[0, 0.6]", "[0, inf]"))
    (d / "nanp.drn").write_text(DRN.replace("[0, 0.6]", "[0, nan]"))
    (d / "flipped.drn").write_text(DRN.replace("[0.3, 0.5]", "[0.5, 0.3]"))
    noise = np.random.default_rng(21).integers(0, 256, 400, dtype=np.uint8).tobytes()
    for ext in ("prism", "drn", "tra", "bmdp", "json", "props", "umb", "toml"):
        (d / f"bin.{ext}").write_bytes(noise)
    (d / "toodeep.prism").write_text(_chain_with("(" * 100_001 + "1" + ")" * 100_001))
    (d / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    (d / "deep.toml").write_text("a = " + "[" * 100_000 + "]" * 100_000)
    (d / "deep.props").write_text('P=? [ F ' + "(" * 5000 + '"done"' + ")" * 5000 + " ]")
    (d / "m.toml").write_text('[[case]]\nname = "x"\nmodel = "zero.prism"\nproperty = \'Pmax=? [F "done"]\'\n')
    _huge_member(d / "A.npz", d / "huge.npz")
    return d


def _huge_member(source: Path, target: Path) -> None:
    """A copy of an abstraction file whose ``imdp_lower`` header claims 10**12 doubles (8 TB)."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_STORED) as out:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "imdp_lower.npy":
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
                data = buf.getvalue() + bytes(64)
            out.writestr(info.filename, data)


CHECK = 'Pmax=? [F "done"]'
GOAL = 'Pmax=? [F "goal"]'

#: (id, argv, text the stderr line must contain, run in a child process)
CASES = [
    # PRISM inputs that crashed Storm's parser with SIGFPE
    ("prism-0/0", ["check", "zero.prism", CHECK], "line 8, column 20: division by zero", True),
    ("prism-1/0", ["check", "one.prism", CHECK], "division by zero", True),
    ("prism-nan", ["check", "nan.prism", CHECK], "division by zero", True),
    ("prism-w-w", ["check", "cancel.prism", CHECK], "division by zero", True),
    ("prism-mod0", ["check", "mod.prism", CHECK], "mod(..., 0)", True),
    ("prism-const0", ["check", "given.prism", CHECK, "--const", "z=0.0"], "division by zero", True),
    ("export-prism-0/0", ["export", "zero.prism", "--format", "drn", "-o", "out.drn"], "division by zero", True),
    ("prism-above-1", ["check", "above.prism", CHECK], "interval bound 1.5 is not a probability", True),
    ("prism-nested-too-deep", ["check", "toodeep.prism", CHECK], "nested more than 100,000 deep", True),
    ("props-nested-too-deep", ["check", "chain.prism", "deep.props"], "deep.props:1: cannot parse property", True),
    ("query-nested-too-deep", ["check", "chain.prism", "Pmax=? [F " + "(" * 5000 + '"done"' + ")" * 5000 + "]"],
     "expressions nested too deeply", True),
    ("workspace-nested-too-deep", ["show", "deep.json"], "deep.json: not a workspace: JSON nested too deeply", False),
    ("manifest-nested-too-deep", ["regress", "deep.toml"], "deep.toml: invalid TOML: nested too deeply", False),
    # non-text files
    ("binary-prism", ["check", "bin.prism", GOAL], "bin.prism: not a PRISM-language text file", False),
    ("binary-drn", ["check", "bin.drn", GOAL], "bin.drn: not a DRN text file", False),
    ("binary-tra", ["check", "bin.tra", GOAL], "bin.tra: not a PRISM explicit .tra text file", False),
    ("binary-bmdp", ["check", "bin.bmdp", GOAL], "bin.bmdp: not a bmdp-tool text file", False),
    ("binary-umb", ["check", "bin.umb", GOAL], "bin.umb: ", False),
    ("binary-props", ["check", "chain.prism", "bin.props"], "bin.props: not a properties text file", False),
    ("binary-workspace", ["show", "bin.json"], "bin.json: not a workspace JSON file", False),
    ("binary-manifest", ["regress", "bin.toml"], "bin.toml: not a TOML manifest", False),
    ("abstraction-as-workspace", ["abstract", "A.npz", "-o", "x.npz"], "A.npz: not a workspace JSON file (it is a zip", False),
    # DRN inputs Storm misreads or rejects without saying where
    ("drn-no-init", ["check", "noinit.drn", GOAL], "noinit.drn: no initial state", False),
    ("drn-upper-inf", ["check", "upinf.drn", GOAL], "upinf.drn: line 16: probability 'inf'", False),
    ("drn-upper-nan", ["check", "nanp.drn", GOAL], "probability 'nan'", False),
    ("drn-lower-above-upper", ["check", "flipped.drn", GOAL], "lower bound > upper bound", False),
    # missing files
    ("missing-model", ["check", "nope.drn", GOAL], "nope.drn: no such file", False),
    ("missing-workspace", ["show", "nope.json"], "nope.json: no such file", False),
    ("missing-abstraction", ["plan", "nope.npz", "--spec", "F goal"], "nope.npz: no such file", False),
    # outputs: bad path, or an input
    ("show-bad-image-type", ["show", "W.json", "-o", "map.xyz"], "map.xyz: unsupported image format '.xyz'", False),
    ("show-output-is-input", ["show", "W.json", "-o", "W.json"], "output W.json is the input file", False),
    ("abstract-output-is-input", ["abstract", "W.json", "-o", "W.json"], "output W.json is the input file", False),
    ("abstract-output-folder-missing", ["abstract", "W.json", "-o", "no/x.npz"], "folder no does not exist", False),
    ("abstract-output-is-folder", ["abstract", "W.json", "-o", "."], "is a folder", False),
    ("plan-output-is-input", ["plan", "A.npz", "--spec", "F goal", "-o", "A.npz"], "output A.npz is the input file", False),
    ("export-output-is-input", ["export", "A.npz", "--format", "drn", "-o", "A.npz"], "output A.npz is the input file", False),
    ("regress-junit-is-manifest", ["regress", "m.toml", "--junit", "m.toml"], "output m.toml is the input file", False),
    # wrong kind of .npz, damaged .npz
    ("policy-as-abstraction", ["plan", "P.npz", "--spec", "F goal"], "P.npz: not an abstraction file: it is a policy file", False),
    ("abstraction-as-policy", ["simulate", "A.npz", "A.npz"], "A.npz: not a policy file: it is an abstraction file", False),
    ("npz-member-claims-8TB", ["plan", "huge.npz", "--spec", "F goal"], "claims shape (1000000000000,)", False),
    # numeric options, range-checked where parsed
    ("abstract-triangles-0", ["abstract", "W.json", "-o", "x.npz", "--triangles", "0"], "--triangles: must be at least 1", False),
    ("abstract-triangles-neg", ["abstract", "W.json", "-o", "x.npz", "--triangles", "-3"], "--triangles: must be at least 1", False),
    ("abstract-density-nan", ["abstract", "W.json", "-o", "x.npz", "--density", "nan"], "--density: must be a finite number", False),
    ("abstract-density-neg", ["abstract", "W.json", "-o", "x.npz", "--density", "-1"], "--density: must be positive", False),
    ("abstract-jobs-0", ["abstract", "W.json", "-o", "x.npz", "--jobs", "0"], "--jobs: must be at least 1", False),
    ("abstract-max-memory-bad", ["abstract", "W.json", "-o", "x.npz", "--max-memory", "lots"], "--max-memory: not a size", False),
    ("abstract-scheduler-bad", ["abstract", "W.json", "-o", "x.npz", "--scheduler", "localhost"],
     "--scheduler: not a Dask scheduler address: 'localhost'", False),
    ("abstract-scheduler-port-0", ["abstract", "W.json", "-o", "x.npz", "--scheduler", "tcp://127.0.0.1:0"],
     "--scheduler: not a Dask scheduler address", False),
    ("abstract-scheduler-and-jobs", ["abstract", "W.json", "-o", "x.npz", "--scheduler", "tcp://127.0.0.1:8786",
                                     "--jobs", "2"], "argument --jobs: not allowed with argument --scheduler", False),
    ("validate-paths-neg", ["validate", "A.npz", "--paths", "-1"], "--paths: must be at least 1", False),
    ("validate-paths-0", ["validate", "A.npz", "--paths", "0"], "--paths: must be at least 1", False),
    ("validate-pairs-0", ["validate", "A.npz", "--pairs", "0"], "--pairs: must be at least 1", False),
    ("validate-dt-0", ["validate", "A.npz", "--dt", "0"], "--dt: must be positive", False),
    ("validate-dt-nan", ["validate", "A.npz", "--dt", "nan"], "--dt: must be a finite number", False),
    ("validate-dt-neg", ["validate", "A.npz", "--dt", "-0.001"], "--dt: must be positive", False),
    ("validate-min-share-2", ["validate", "A.npz", "--min-share", "2"], "--min-share: must lie in [0, 1]", False),
    ("validate-seed-neg", ["validate", "A.npz", "--seed", "-1"], "--seed: must be 0 or more", False),
    ("simulate-seed-neg", ["simulate", "A.npz", "P.npz", "--seed", "-1"], "--seed: must be 0 or more", False),
    ("simulate-runs-0", ["simulate", "A.npz", "P.npz", "--runs", "0"], "--runs: must be at least 1", False),
    ("simulate-max-time-inf", ["simulate", "A.npz", "P.npz", "--max-time", "inf"], "--max-time: must be a finite", False),
    ("run-seed-neg", ["run", "--workspace", "W.json", "--seed", "-1"], "--seed: must be 0 or more", False),
    ("run-density-inf", ["run", "--workspace", "W.json", "--density", "inf"], "--density: must be a finite", False),
    ("regress-jobs-0", ["regress", "m.toml", "--jobs", "0"], "--jobs: must be at least 1", False),
    ("dfa-max-states-0", ["dfa", "F a", "--max-dfa-states", "0"], "--max-dfa-states: must be at least 1", False),
    ("workspace-size-10", ["workspace", "warehouse", "--size", "10", "-o", "w.json"],
     "warehouse size must be a whole number of metres from 11 to 1000, got 10", False),
    ("workspace-too-many-picks", ["workspace", "warehouse", "--size", "12", "--picks", "40", "-o", "w.json"],
     "room for 1 to 10 pick regions, got 40", False),
    ("workspace-seed-neg", ["workspace", "warehouse", "--size", "12", "--seed", "-1", "-o", "w.json"],
     "--seed: must be 0 or more", False),
    ("workspace-output-folder-missing", ["workspace", "warehouse", "--size", "12", "-o", "no/w.json"],
     "folder no does not exist", False),
    ("workspace-no-kind", ["workspace"], "the following arguments are required: KIND", False),
    # resources, refused before the work starts
    ("abstract-1e9-coordinates", ["abstract", "far.json", "-o", "x.npz"], "refusing to build: the abstraction would need about", False),
    ("abstract-over-budget", ["abstract", "W.json", "-o", "x.npz", "--max-memory", "10M"], "raise the budget with --max-memory", False),
    ("run-over-budget", ["run", "--workspace", "far9.json", "--out", "runout"], "refusing to build", False),
    # the warehouse's build in one process fits in 400 MB (estimated 210 MB), its phiG plan (about 4 million
    # product transitions, estimated 475 MB with the compiled kernels) does not
    ("run-plans-over-budget", ["run", "--workspace", str(WAREHOUSE), "--out", "runout", "--jobs", "1",
                               "--max-memory", "400M"],
     "refusing to start: planning phiG on this map would need about", False),
    ("plan-over-budget", ["plan", "A.npz", "--spec", "F goal", "--max-memory", "1K"],
     "refusing to plan 'F goal': its product", False),
    ("plan-max-memory-bad", ["plan", "A.npz", "--spec", "F goal", "--max-memory", "lots"], "--max-memory: not a size",
     False),
    ("dfa-state-limit", ["dfa", SEQUENCE, "--max-dfa-states", "5"], "more than 5 states", False),
    ("dfa-transition-limit", ["dfa", FOURTEEN, "--max-dfa-states", "20000"], "more than 200,000 transitions", False),
    # the main job's specs need regions the map lacks: refused before the build
    ("run-map-without-spec-regions", ["run", "--workspace", "W.json", "--out", "runout"], "phiG needs the regions p1", False),
]


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir")
            for p in sorted(folder.rglob("*"))}


def _run(argv: list[str], folder: Path, child: bool, capsys) -> tuple[int, str]:
    """Run the CLI in ``folder``: (exit status, stderr). ``child``: in a forked child (Storm preloaded),
    whose death by a signal is returned as 128 + the signal number."""
    if child:
        return _run_forked(argv, folder)
    old = os.getcwd()
    os.chdir(folder)
    try:
        try:
            status = main(argv)
        except SystemExit as exc:  # argparse usage errors
            status = exc.code
    finally:
        os.chdir(old)
    return status, capsys.readouterr().err


def _run_forked(argv: list[str], folder: Path) -> tuple[int, str]:
    from bmdp_mc.io.stormpy_models import import_stormpy

    import_stormpy()
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: stderr into the pipe, stdout discarded
        os.close(rfd)
        status = 99
        try:
            sys.stderr = os.fdopen(wfd, "w")
            sys.stdout = open(os.devnull, "w")
            os.chdir(folder)
            status = main(argv)
            sys.stderr.flush()
        finally:
            os._exit(status)
    os.close(wfd)
    with os.fdopen(rfd) as f:
        err = f.read()
    _, status = os.waitpid(pid, 0)
    return (128 + os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)), err


@pytest.mark.parametrize("argv, expected, child", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_nothing_touched(folder, capsys, argv, expected, child):
    before = _snapshot(folder)
    status, err = _run(argv, folder, child, capsys)
    assert status == 2, err
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1 and err.endswith("\n"), err
    command = argv[:2] if argv[:2] == ["workspace", "warehouse"] else argv[:1]  # a command with kinds
    assert err.startswith(f"bmdp-mc {' '.join(command)}: error: "), err
    assert expected in err
    assert _snapshot(folder) == before  # inputs unchanged, no output or temporary file left


def test_debug_shows_the_traceback(folder, capsys):
    for argv in (["--debug", "show", "bin.json"], ["show", "bin.json", "--debug"]):
        status, err = _run(argv, folder, False, capsys)
        lines = err.splitlines()
        assert status == 2 and lines[0].startswith("Traceback") and len(lines) > 3
        assert lines[-1].startswith("bmdp-mc show: error: bin.json: not a workspace JSON file")


def test_an_internal_error_is_one_line_exit_3(folder, capsys, monkeypatch):
    from bmdp_mc.commands import dfa

    def broken(args):
        raise RuntimeError("something\nwent wrong")

    monkeypatch.setattr(dfa, "run", broken)
    status, err = _run(["dfa", "F a"], folder, False, capsys)
    assert status == 3
    assert err == ("bmdp-mc dfa: error: internal error: RuntimeError: something went wrong "
                   "(rerun with --debug for the traceback)\n")


def test_stdout_closed_early_is_quiet(tmp_path):
    """``bmdp-mc dfa ... | head -1``: no BrokenPipeError traceback, exit 141 (128 + SIGPIPE)."""
    # parenthesised: PRISM's precedence reads it the same way, so dfa prints no warning on stderr
    proc = subprocess.Popen([sys.executable, "-m", "bmdp_mc.cli", "dfa", " & ".join(f"(F p{i})" for i in range(1, 9))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "PYTHONPATH": str(ROOT)})
    proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert err == ""


def test_interrupt_prints_one_line_and_exits_130(folder, capsys, monkeypatch):
    from bmdp_mc.commands import dfa

    def interrupted(args):
        signal.raise_signal(signal.SIGINT)  # to this thread: delivered before the next line
        raise AssertionError("not reached")

    monkeypatch.setattr(dfa, "run", interrupted)
    status, err = _run(["dfa", "F a"], folder, False, capsys)
    assert (status, err) == (130, "interrupted\n")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored for the caller


@pytest.mark.slow
def test_run_folder_complete_marker_and_corrupt_cache(tmp_path, monkeypatch):
    """The main job's folder: ``complete`` written last; an interrupted run removes it and leaves every
    file whole; an unreadable cache entry is rebuilt with one notice."""
    from bmdp_mc import simulation
    from bmdp_mc.abstraction import load
    from bmdp_mc.experiment import COMPLETE, run_main_job
    from bmdp_mc.planning import load_policy

    (tmp_path / "W.json").write_text(json.dumps(SMALL))
    out = tmp_path / "out"
    options = dict(out=out, runs=10, density=300, jobs=1, specs={"reach": "F goal"})
    run_main_job(tmp_path / "W.json", **options)
    marker = json.loads((out / COMPLETE).read_text())
    assert "reach_policy.npz" in marker["files"] and "table.md" in marker["files"]
    (entry,) = (out / "cache").iterdir()
    entry.write_bytes(entry.read_bytes()[:1000])  # e.g. a full disk

    real = simulation.simulate

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation, "simulate", interrupted)
    log: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        run_main_job(tmp_path / "W.json", log=log.append, **options)
    notices = [line for line in log if "rebuilding" in line]
    assert len(notices) == 1 and notices[0].startswith(f"abstraction: rebuilding the unreadable cache entry ({entry}: ")
    assert not (out / COMPLETE).exists()
    abstraction = load(entry)  # rebuilt, whole
    load_policy(out / "reach_policy.npz", abstraction)  # the policy file is whole
    assert not [p.name for p in out.rglob(".*")]  # no temporary file left

    monkeypatch.setattr(simulation, "simulate", real)
    log.clear()
    run_main_job(tmp_path / "W.json", log=log.append, **options)
    assert (out / COMPLETE).exists() and any(line.startswith("abstraction: cached") for line in log)


def test_deeply_nested_prism_expressions_parse(tmp_path):
    """Storm's parser used to overflow the 8 MiB stack (SIGSEGV) at about 1,500 nested parentheses; it
    now runs on a bigger one: 20,000 levels read as the plain model."""
    (tmp_path / "deep.prism").write_text(_chain_with("[0.3, " + "(" * 20_000 + "0.5+w" + ")" * 20_000 + "]"))
    (tmp_path / "flat.prism").write_text(_chain_with("[0.3, 0.5+w]"))
    status, err = _run_forked(["check", "deep.prism", CHECK], tmp_path)
    assert (status, err) == (0, "")
    from bmdp_mc.checking import check

    assert check(tmp_path / "deep.prism", CHECK).upper == check(tmp_path / "flat.prism", CHECK).upper


@pytest.mark.parametrize("command", ["workspace", "show", "check", "regress", "export", "dfa", "abstract", "validate", "plan",
                                     "simulate", "run"])
def test_help_of_every_command(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0 and "--debug" in capsys.readouterr().out
