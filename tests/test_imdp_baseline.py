"""The iMDP baseline (bmdp_mc.baselines.imdp_sampling): the chain's drift against the SDE's, walls and corners
as failure, the controller against a brute-force nearest sample, reproducibility, success rising with
the budget (simulated with the shared simulator), the value against the simulated discounted success,
the DFA product on a detour task, the main job's rows and option errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bmdp_mc.baselines import imdp_sampling as M
from bmdp_mc.cli import main
from bmdp_mc.errors import BmdpError, PropertyError
from bmdp_mc.experiment import run_main_job
from bmdp_mc.methods import Context
from bmdp_mc.region_automaton import RegionAutomaton
from bmdp_mc.simulation import STATUS
from bmdp_mc.triangulation import triangulate
from bmdp_mc.workspace import load_workspace, parse_workspace

CORRIDOR = "models/workspaces/corridor.json"
#: Robot-time cap of the tests' simulations, s (the corridor's good runs take about 13 s).
HORIZON = 40.0


@pytest.fixture(scope="module")
def corridor():
    ws = load_workspace(CORRIDOR)
    return ws, triangulate(ws)


@pytest.fixture(scope="module")
def large(corridor):
    """A 2000-sample iMDP policy on the corridor and 300 simulated runs of it."""
    ws, tri = corridor
    policy = M.run_imdp(ws, "F goal", seconds=None, samples=2000, seed=0)
    return policy, M.simulate_imdp(policy, triangulation=tri, runs=300, seed=11, max_time=HORIZON)


def _square_chain(samples: int) -> M._Chain:
    ws = parse_workspace({"bounds": [0, 0, 2, 2], "regions": {"goal": [1.8, 1.8, 2, 2]}, "start": [0.5, 0.5]})
    automaton = RegionAutomaton(np.array([[0, 1], [1, 1]]), 0, np.array([False, True]), np.array([False, False]))
    chain = M._Chain(ws, automaton, np.random.default_rng(0))
    while chain.n < samples:
        chain.round(M.BATCH)
    return chain


def test_chain_drift_is_the_sde_drift():
    """Local consistency of the mean: away from the walls, the chain's mean displacement under u is
    u dt (slope 1 within 5 %), each mean within the sample spacing of x + u dt."""
    chain = _square_chain(1000)
    rng = np.random.default_rng(5)
    x = rng.uniform(0.6, 1.4, size=(400, 2))
    angle, radius = rng.uniform(0, 2 * np.pi, 400), chain.umax * np.sqrt(rng.random(400))
    u = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
    tau = chain.hold()
    nb, w = chain.transitions(x, u[:, None, :], tau)
    assert np.allclose(w.sum(axis=2), 1.0) and (w >= 0).all()
    mean = (w[..., None] * chain.points[nb]).sum(axis=2)[:, 0]
    drift = tau * u
    slope = float(((mean - x) * drift).sum() / (drift * drift).sum())
    assert abs(slope - 1) < 0.05
    spacing = math.sqrt(chain.area / chain.n)
    err = np.linalg.norm(mean - x - drift, axis=1)
    assert np.median(err) < 0.4 * spacing and err.max() < 1.5 * spacing


def test_wall_is_failure():
    """Boundary samples have value 0 and no control. From next to a wall, a control whose mean step
    crosses it fails outright (no successor mass); heading along the wall sends part of the mass to
    failure (successors whose segment touches the wall, boundary samples), heading away almost none
    (the mean is then 3.7 standard deviations of the step from the wall)."""
    chain = _square_chain(1000)
    boundary = np.setdiff1d(np.arange(chain.size), chain.interior_rows)
    assert len(boundary) == chain.b > 0
    assert (chain.value[boundary] == 0).all() and np.isnan(chain.control[boundary]).all()
    x = np.column_stack([np.full(50, 0.01), np.linspace(0.5, 1.5, 50)])
    tau = chain.hold()

    def failure(direction):
        nb, w = chain.transitions(x, np.broadcast_to(direction, (50, 1, 2)), tau)
        assert (w >= 0).all() and (w.sum(axis=2) <= 1 + 1e-12).all()
        return 1 - w.sum(axis=2) + (w * np.isin(nb, boundary)).sum(axis=2)

    assert (failure(np.array([-chain.umax, 0.0])) == 1).all()
    assert failure(np.array([0.0, chain.umax])).mean() > 0.1
    assert failure(np.array([chain.umax, 0.0])).mean() < 1e-3


def test_step_past_a_corner_can_fail(corridor):
    """Steps that pass the corridor's inside corner (8, 2) at a growing distance (mean step inside the
    free space) lose a shrinking share of their mass to failure: successors whose segment from the
    state cuts the wall fail."""
    ws, _ = corridor
    automaton = RegionAutomaton(np.array([[0, 1], [1, 1]]), 0, np.array([False, True]), np.array([False, False]))
    chain = M._Chain(ws, automaton, np.random.default_rng(0))
    while chain.n < 1000:
        chain.round(M.BATCH)
    boundary = np.setdiff1d(np.arange(chain.size), chain.interior_rows)
    tau, u = chain.hold(), np.array([1.0, 1.0]) / math.sqrt(2)
    shares = []
    for offset in (0.02, 0.04, 0.08, 0.15):
        x = np.array([8.0, 2.0]) - u * tau / 2 + np.array([offset, -offset]) / math.sqrt(2)
        x = x + np.random.default_rng(1).normal(0, 0.003, (30, 2))
        nb, w = chain.transitions(x, np.broadcast_to(u, (30, 1, 2)), tau)
        assert (w.sum(axis=2) > 0).all()  # the mean step itself stays clear of the corner
        shares.append(float((1 - w.sum(axis=2) + (w * np.isin(nb, boundary)).sum(axis=2)).mean()))
    assert shares[0] > 0.3 and shares[-1] < 0.05 and shares == sorted(shares, reverse=True)


def test_terminal_values(large):
    """Accepting DFA states have value 1 at every interior sample; the live one's values are in [0, 1]."""
    policy, _ = large
    A = policy.automaton
    assert (policy.value[:, A.accepting] == 1).all()
    live = ~A.accepting & ~A.rejecting
    v = policy.value[:, live]
    assert (v >= 0).all() and (v <= 1).all()
    assert np.isfinite(policy.control[:, live]).all() and np.isnan(policy.control[:, ~live]).all()
    assert (np.linalg.norm(policy.control[:, live], axis=-1) <= policy.workspace.robot.umax * (1 + 1e-12)).all()


def test_controller_is_nearest_sample(large):
    """The controller gives the control of the nearest interior sample (brute force) in the run's DFA state."""
    policy, _ = large
    rng = np.random.default_rng(3)
    pts = rng.uniform((0, 0), (10, 2), size=(200, 2))
    z = np.zeros(200, dtype=np.int64)
    z[::2] = policy.automaton.initial
    nearest = np.argmin(((pts[:, None, :] - policy.points[None]) ** 2).sum(axis=2), axis=1)
    got = M.ImdpController(policy)(pts, np.zeros(200, dtype=np.int64), z, 0.0)
    assert np.array_equal(got, policy.control[nearest, z], equal_nan=True)


def test_seeded_runs_are_reproducible(corridor):
    """The same seed and sample budget give the same chain, policy and simulated runs; another seed not."""
    ws, tri = corridor
    a = M.run_imdp(ws, "F goal", seconds=None, samples=200, seed=4)
    b = M.run_imdp(ws, "F goal", seconds=None, samples=200, seed=4)
    c = M.run_imdp(ws, "F goal", seconds=None, samples=200, seed=5)
    assert a.rounds == b.rounds == 200 // M.BATCH and a.stopped == "samples" and a.boundary == b.boundary
    for name in ("points", "value", "control"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
    assert not np.array_equal(a.points, c.points)
    sa = M.simulate_imdp(a, triangulation=tri, runs=50, seed=2, max_time=HORIZON)
    sb = M.simulate_imdp(b, triangulation=tri, runs=50, seed=2, max_time=HORIZON)
    assert np.array_equal(sa.status, sb.status) and np.array_equal(sa.time, sb.time)


def test_success_rises_with_the_budget(corridor, large):
    """48 samples (too sparse for the values to reach the start) against 2000, two iMDP seeds each at
    the small budget: the small budget's pooled success lies below 0.15 and the large one's above 0.85.
    Both are far from the thresholds: with 300 runs a binomial standard error is at most 0.029, so the
    thresholds are over 5 standard errors from the measured 0.0 and 1.0."""
    ws, tri = corridor
    small = []
    for seed in (0, 1):
        policy = M.run_imdp(ws, "F goal", seconds=None, samples=48, seed=seed)
        small.append(M.simulate_imdp(policy, triangulation=tri, runs=150, seed=20 + seed, max_time=HORIZON))
    p_small = sum(o.successes for o in small) / sum(o.runs for o in small)
    p_large = large[1].successes / large[1].runs
    assert p_small < 0.15 < 0.85 < p_large


def test_value_matches_simulated_discounted_success(large):
    """Once the values have spread to the start (2000 samples; at 1000 the west end still lags), the
    iMDP value at the start estimates E[exp(-rate T) 1{accept}] of the simulated runs within 0.02 (their
    standard error is below 0.001: nearly all succeed, in 12-14 s)."""
    policy, outcome = large
    hits = np.where(outcome.status == STATUS.index("success"), np.exp(-M.DISCOUNT_RATE * outcome.time), 0.0)
    assert hits.std() / math.sqrt(len(hits)) < 1e-3
    assert abs(policy.start_value() - hits.mean()) < 0.02


def test_product_follows_the_dfa():
    """A detour task F(a & F goal) with ``a`` behind the start: the first DFA state drives west, the
    one after ``a`` east, and the simulated runs succeed (visiting ``a`` first, by the simulator's DFA)."""
    ws = parse_workspace({
        "bounds": [0, 0, 8, 2], "regions": {"a": [0, 0.5, 0.6, 1.5], "goal": [7, 0.5, 7.6, 1.5]},
        "start": [2, 1], "robot": {"sigma": 0.1, "umax": 1.0},
    })
    policy = M.run_imdp(ws, "F (a & F goal)", seconds=None, samples=600, seed=1)
    A = policy.automaton
    z0 = int(A.table[A.initial, 0])
    z1 = int(A.table[z0, 1 + ws.region_names.index("a")])
    assert z1 != z0 and not A.accepting[z1] and not A.rejecting[z1]
    mid = (np.abs(policy.points[:, 0] - 3) < 1) & (np.abs(policy.points[:, 1] - 1) < 0.5)
    assert (policy.control[mid, z0, 0] < 0).mean() > 0.9
    assert (policy.control[mid, z1, 0] > 0).mean() > 0.9
    outcome = M.simulate_imdp(policy, runs=100, seed=3, max_time=HORIZON)
    assert outcome.successes >= 90


def test_main_job_rows(corridor, tmp_path):
    """The main job's rows: one per spec with the iMDP fields; the budget comes from the context's
    options and the density cap from its density (here the cap stops the loop first)."""
    ws, _ = corridor
    density = 64.5 / ws.free.area  # a cap of floor(64.5) = 64 samples
    context = Context(ws, tmp_path, runs=20, seed=0, density=density, jobs=1, log=lambda s: None,
                      options={"imdp_seconds": 600.0})
    (row,) = M.main_job_rows(context, {"reach": "F goal"})
    r = row.to_json()
    assert r["method"] == "imdp" and r["spec"] == "reach" and r["formula"] == "F goal"
    assert r["abstraction_seconds"] is None and r["lower"] is None and r["upper"] is None
    assert r["states"] == 64 and r["stopped"] == "density" and r["product_states"] == 64
    assert r["budget_seconds"] == 600.0 and 0 <= r["value"] <= 1 and r["policy_seconds"] > 0
    assert r["runs"] == 20 and r["success_rate"] == (20 - sum(r["failures"].values())) / 20


def test_main_job_table_and_cli(tmp_path, capsys):
    """``run_main_job`` finds the method by name and writes its rows to table.md and results.json; the
    CLI's ``--imdp-seconds`` must be positive."""
    rows = run_main_job(CORRIDOR, out=tmp_path, runs=5, seed=1, density=1.0, methods=("imdp",),
                        specs={"reach": "F goal"}, options={"imdp_seconds": 30.0})
    assert [(r.method, r.spec) for r in rows] == [("imdp", "reach")]
    assert "| imdp | reach | - |" in (tmp_path / "table.md").read_text()
    saved = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert saved[0]["method"] == "imdp" and saved[0]["states"] == int(load_workspace(CORRIDOR).free.area)
    with pytest.raises(SystemExit) as exc:
        main(["run", "--with-imdp", "--imdp-seconds", "0"])
    assert exc.value.code == 2 and "--imdp-seconds" in capsys.readouterr().err


def test_budgets_stop_the_loop(corridor):
    """A tiny time budget stops after the first round; the density cap stops before the sample budget."""
    ws, _ = corridor
    p = M.run_imdp(ws, "F goal", seconds=1e-9, seed=0)
    assert p.stopped == "time" and p.rounds == 1 and p.num_points == M.BATCH
    cap = int(math.floor(2.0 * ws.free.area))
    p = M.run_imdp(ws, "F goal", seconds=None, samples=10 * cap, density=2.0, seed=0)
    assert p.stopped == "density" and p.num_points == cap


@pytest.mark.parametrize("kwargs, culprit", [
    ({"seconds": 0}, "seconds"), ({"seconds": float("nan")}, "seconds"), ({"samples": 0}, "samples"),
    ({"samples": 1.5}, "samples"), ({"samples": 3}, "samples"), ({"density": -1}, "density"),
    ({"density": 0.01}, "density"), ({"seed": -1}, "seed"),
])
def test_bad_options(corridor, kwargs, culprit):
    ws, _ = corridor
    with pytest.raises(M.ImdpError, match=culprit):
        M.run_imdp(ws, "F goal", **{"seconds": None, "samples": 64, **kwargs})


def test_unknown_atom(corridor):
    ws, _ = corridor
    with pytest.raises(PropertyError, match="'nowhere'"):
        M.run_imdp(ws, "F nowhere", seconds=None, samples=64)
    assert issubclass(M.ImdpError, BmdpError)
