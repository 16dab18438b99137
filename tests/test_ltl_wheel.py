"""The grammar and the bundled warehouse ship inside the wheel, and a non-editable install parses
formulas with the grammar and finds the warehouse from any directory."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _build_wheel(src: Path, out: Path) -> Path:
    """Build the project's wheel offline if the local setuptools can, else in pip's isolated env."""
    base = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out)]
    for extra in (["--no-build-isolation"], []):
        done = subprocess.run([*base, *extra, str(src)], capture_output=True, text=True, check=False)
        wheels = list(out.glob("bmdp_mc-*.whl"))
        if done.returncode == 0 and wheels:
            return wheels[0]
    pytest.fail(f"could not build the wheel:\n{done.stderr[-2000:]}")


@pytest.mark.slow
def test_wheel_contains_grammar_and_installed_copy_uses_it(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("bmdp_mc", "grammars", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    wheel = _build_wheel(src, tmp_path / "dist")

    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
        assert "bmdp_mc/grammars/cosafe_ltl.lark" in names
        shipped = archive.read("bmdp_mc/grammars/cosafe_ltl.lark")
        archive.extractall(tmp_path / "site")
    assert shipped == (ROOT / "grammars" / "cosafe_ltl.lark").read_bytes()
    assert "bmdp_mc/models/warehouse.json" in names
    packages = {p.relative_to(src).as_posix() for p in (src / "bmdp_mc").rglob("__init__.py")}
    assert packages <= set(names), sorted(packages - set(names))  # every subpackage ships

    probe = (
        "import importlib.resources, bmdp_mc.ltl as ltl\n"
        "grammar = importlib.resources.files('bmdp_mc.grammars').joinpath('cosafe_ltl.lark')\n"
        "print(ltl.__file__); print(grammar)\n"
        "print(ltl.to_dfa('(!p9 U (p1|p3)) & (!p9 U (p2|p4)) & (!p9 U (p5|p6|p7|p8)) & F p9').num_states)\n"
        "from bmdp_mc.experiment import DEFAULT_WORKSPACE; from bmdp_mc.workspace import load_workspace\n"
        "print(DEFAULT_WORKSPACE); print(load_workspace(DEFAULT_WORKSPACE).name)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    done = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    module, grammar, states, warehouse, name = done.stdout.splitlines()
    site = str(tmp_path / "site")
    assert module.startswith(site) and grammar.startswith(site) and warehouse.startswith(site)
    assert states == "10" and name == "warehouse"
