"""The main job (cache, table, JSON, plots) and the plan / simulate / run command lines."""

from __future__ import annotations

import json

import pytest

from bmdp_mc.abstraction import build
from bmdp_mc.cli import main
from bmdp_mc.experiment import format_table, run_main_job

CORRIDOR = "models/workspaces/corridor.json"
SPECS = {"reach": "F goal"}


@pytest.fixture(scope="module")
def abstraction_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("abs") / "corridor.npz"
    build(CORRIDOR, density=200, triangles=40, jobs=1).save(path)
    return path


def test_main_job_writes_table_json_plots_and_reuses_the_cache(tmp_path):
    out = tmp_path / "out"
    rows = run_main_job(CORRIDOR, out=out, runs=20, seed=1, density=200, triangles=40, jobs=1, specs=SPECS)
    assert [(r.method, r.spec) for r in rows] == [("bmdp", "reach")]
    row = rows[0].to_json()
    for key in ("method", "spec", "abstraction_seconds", "policy_seconds", "success_rate", "lower", "upper"):
        assert key in row
    assert row["cached"] is False and 0.0 <= row["lower"] <= row["upper"] <= 1.0 + 1e-9
    assert (out / "table.md").read_text().strip() == format_table(rows)
    saved = json.loads((out / "results.json").read_text())
    assert saved["rows"][0]["spec"] == "reach" and saved["runs"] == 20
    for name in ("reach_route.png", "reach_values.png", "reach_trajectories.png", "reach_policy.npz", "report.html"):
        assert (out / name).stat().st_size > 0
    cache = sorted((out / "cache").iterdir())
    again = run_main_job(CORRIDOR, out=out, runs=20, seed=1, density=200, triangles=40, jobs=1, specs=SPECS)
    assert again[0].extra["cached"] is True
    assert sorted((out / "cache").iterdir()) == cache  # served from the cache, not rebuilt
    assert again[0].abstraction_seconds == rows[0].abstraction_seconds
    assert again[0].success_rate == rows[0].success_rate  # same seed
    run_main_job(CORRIDOR, out=out, runs=5, seed=1, density=150, triangles=40, jobs=1, specs=SPECS)
    assert len(list((out / "cache").iterdir())) == 2  # another density: another abstraction


def test_unknown_method(tmp_path):
    from bmdp_mc.errors import BmdpError

    with pytest.raises(BmdpError, match="not available"):
        run_main_job(CORRIDOR, out=tmp_path, triangles=40, methods=("bmdp", "nosuch"), specs=SPECS)


def test_plan_and_simulate_cli(abstraction_file, tmp_path, capsys):
    policy = tmp_path / "policy.npz"
    assert main(["plan", str(abstraction_file), "--spec", "F goal", "-o", str(policy), "--json"]) == 0
    planned = json.loads(capsys.readouterr().out)
    for key in ("spec", "dfa_states", "product_states", "pessimistic", "optimistic", "seconds"):
        assert key in planned
    assert set(planned["seconds"]) >= {"dfa", "product", "solve", "total"}
    assert set(planned["pessimistic"]) == {"lower", "upper"}
    assert main(["simulate", str(abstraction_file), str(policy), "--runs", "20", "--seed", "2", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    for key in ("runs", "successes", "success_rate", "ci95", "failures", "mean_time"):
        assert key in sim
    assert sim["runs"] == 20 and {"obstacle", "timeout"} <= set(sim["failures"])
    assert sim["successes"] + sum(sim["failures"].values()) == 20
    assert main(["simulate", str(abstraction_file), str(policy), "--runs", "20", "--seed", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == sim  # seeded
    assert main(["simulate", str(abstraction_file), str(policy), "--runs", "5", "--policy", "optimistic",
                 "--max-time", "30"]) == 0
    assert "optimistic policy" in capsys.readouterr().out


def test_plan_warns_where_prisms_precedence_reads_the_spec_otherwise(abstraction_file, capsys):
    """``plan --spec`` reads bmdp_mc's own LTL syntax; where PRISM would read the text otherwise, one warning
    line names both readings (and nothing is refused); a parenthesised spec plans without it."""
    assert main(["plan", str(abstraction_file), "--spec", "F goal & F goal", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "(F goal) & (F goal) in bmdp_mc" in captured.err
    assert json.loads(captured.out)["spec"] == "F goal & F goal"
    assert main(["plan", str(abstraction_file), "--spec", "(F goal) & (F goal)", "--json"]) == 0
    assert capsys.readouterr().err == ""


def test_cli_errors(abstraction_file, tmp_path, capsys):
    assert main(["plan", str(abstraction_file), "--spec", "F p9"]) == 2
    err = capsys.readouterr().err
    assert "p9" in err and "goal" in err and len(err.strip().splitlines()) == 1
    other = tmp_path / "other.npz"
    build(CORRIDOR, density=100, triangles=40, jobs=1).save(other)
    policy = tmp_path / "policy.npz"
    assert main(["plan", str(abstraction_file), "--spec", "F goal", "-o", str(policy)]) == 0
    capsys.readouterr()
    assert main(["simulate", str(other), str(policy), "--runs", "2"]) == 2
    assert "another abstraction" in capsys.readouterr().err


def test_run_cli_json(tmp_path, capsys, monkeypatch):
    import bmdp_mc.experiment as mj

    monkeypatch.setattr(mj, "SPECS", SPECS)  # the corridor has no warehouse regions
    assert main(["run", "--workspace", CORRIDOR, "--runs", "5", "--out", str(tmp_path), "--density", "200",
                 "--triangles", "40", "--jobs", "1", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows[0]["method"] == "bmdp" and rows[0]["spec"] == "reach"
    assert (tmp_path / "table.md").exists()
