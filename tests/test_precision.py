"""Certified precision on small probabilities, the PCTL operators by duality, bound queries, formulas.

Oracles: exact rational answers (``fractions``) on small chains, hand-worked interval DTMCs, and Storm
(skipped where stormpy is absent) on random interval MDPs.
"""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import bmdp_mc
from bmdp_mc import IMDP
from bmdp_mc.checking import check_model
from bmdp_mc.cli import main
from bmdp_mc.solvers import IVI, Problem, solve
from bmdp_mc.solvers._random import random_imdp

COMBOS = [(True, "min"), (True, "max"), (False, "min"), (False, "max")]


def failure_chain(n: int, f: Fraction, f_hi: Fraction | None = None) -> IMDP:
    """States 0..n-1 each fail (to ``n``) with probability f (an interval [f, f_hi]) or move on; ``n + 1`` is done."""
    hi = f if f_hi is None else f_hi
    choices = {}
    for s in range(n):
        choices[s] = {"go": {s + 1 if s + 1 < n else n + 1: (float(1 - hi), float(1 - f)), n: (float(f), float(hi))}}
    choices[n] = {"stay": {n: 1.0}}
    choices[n + 1] = {"stay": {n + 1: 1.0}}
    return IMDP.from_dict(choices, labels={"fail": [n], "done": [n + 1]})


def exact_dtmc(rows: dict[int, dict[int, Fraction]], target: set[int], n: int) -> list[Fraction]:
    """Exact reachability probabilities of a DTMC by Gaussian elimination over the rationals (states that
    cannot reach the target must be absorbing non-targets)."""
    x = [Fraction(1) if s in target else Fraction(0) for s in range(n)]
    unknown = [s for s in range(n) if s not in target and rows[s] != {s: Fraction(1)}]
    index = {s: i for i, s in enumerate(unknown)}
    A = [[Fraction(0)] * (len(unknown) + 1) for _ in unknown]
    for s in unknown:
        i = index[s]
        A[i][i] += 1
        for t, p in rows[s].items():
            if t in target:
                A[i][-1] += p
            elif t in index:
                A[i][index[t]] -= p
    for c in range(len(unknown)):
        pivot = next(r for r in range(c, len(unknown)) if A[r][c] != 0)
        A[c], A[pivot] = A[pivot], A[c]
        for r in range(len(unknown)):
            if r != c and A[r][c] != 0:
                factor = A[r][c] / A[c][c]
                A[r] = [a - factor * b for a, b in zip(A[r], A[c])]
    for s in unknown:
        i = index[s]
        x[s] = A[i][-1] / A[i][i]
    return x


# ---------------------------------------------------------------------- small probabilities
@pytest.mark.parametrize("n", [3, 10, 40])
def test_failure_chain_is_right_to_the_relative_precision(n):
    f = Fraction(1, 10**9)
    model = failure_chain(n, f)
    exact = 1 - (1 - f) ** n
    sol = solve(Problem.reach(model, model.labels["fail"]))
    assert sol.converged and sol.relative and sol.precision == 1e-6
    assert abs(Fraction(float(sol.values[0])) - exact) <= Fraction(1, 10**6) * exact
    rounding = Fraction(1, 10**12) * exact  # the model's 1e-9 is a float, not the rational
    assert sol.below[0] <= exact + rounding and exact - rounding <= sol.above[0]
    # an absolute precision of 1e-10 says nothing about a value of 1e-9 * n: it is reported as asked
    loose = solve(Problem.reach(model, model.labels["fail"]), IVI(precision=1e-2, relative=False))
    assert loose.error_bound <= 1e-2


def test_interval_failure_chain_both_resolutions():
    n, f, f_hi = 12, Fraction(1, 10**9), Fraction(3, 10**9)
    model = failure_chain(n, f, f_hi)
    for nature, p in (("min", f), ("max", f_hi)):
        exact = 1 - (1 - p) ** n
        sol = solve(Problem.reach(model, model.labels["fail"], nature=nature), IVI(precision=1e-9))
        assert abs(Fraction(float(sol.values[0])) - exact) <= Fraction(1, 10**9) * exact


def brp_like(chunks: int, retries: int, loss: Fraction) -> tuple[IMDP, dict, int]:
    """Send ``chunks`` chunks, each retried up to ``retries`` times after a loss; a delayed message waits a
    step with probability 1/2 (a self-loop). Error when a chunk is lost ``retries + 1`` times."""
    rows: dict[int, dict[int, Fraction]] = {}
    state = {}
    for c in range(chunks):
        for r in range(retries + 1):
            state[c, r] = len(state)
    error, done = len(state), len(state) + 1
    half = Fraction(1, 2)
    for (c, r), s in state.items():
        lost = state[c, r + 1] if r < retries else error
        nxt = state[c + 1, 0] if c + 1 < chunks else done
        rows[s] = {s: half, lost: half * loss, nxt: half * (1 - loss)}
    rows[error] = {error: Fraction(1)}
    rows[done] = {done: Fraction(1)}
    model = IMDP.from_dict({s: {"tick": {t: float(p) for t, p in row.items()}} for s, row in rows.items()},
                           labels={"error": [error], "done": [done]})
    return model, rows, error


def test_brp_like_small_error_probability_against_fractions():
    model, rows, error = brp_like(chunks=16, retries=2, loss=Fraction(1, 1000))
    exact = exact_dtmc(rows, {error}, model.num_states)[0]
    assert 1e-9 < exact < 1e-7  # 16 * 1e-9
    result = check_model(model, 'P=? [F "error"]')
    assert abs(Fraction(result.value) - exact) <= Fraction(1, 10**6) * exact
    assert result.error_bound <= 1e-6 * float(exact)
    tight = check_model(model, 'P=? [F "error"]', precision=1e-12)
    assert abs(Fraction(tight.value) - exact) <= Fraction(1, 10**12) * exact


def test_value_zero_is_exact_and_tiny_values_relative():
    """A value of exactly 0 comes from the qualitative step; a value of 1e-40 keeps its digits."""
    p = 1e-40
    model = IMDP.from_dict(
        {0: {"a": {1: p, 2: 1 - p}}, 1: {"s": {1: 1.0}}, 2: {"s": {2: 1.0}}, 3: {"s": {2: 1.0}}},
        labels={"goal": [1]},
    )
    for nature in ("min", "max"):
        sol = solve(Problem.reach(model, model.labels["goal"], nature=nature))
        assert sol.values[3] == 0.0 and sol.values[2] == 0.0
        assert sol.values[0] == pytest.approx(p, rel=1e-6)


# ---------------------------------------------------------------------- PCTL operators, hand-worked
def idtmc() -> IMDP:
    """0 -> 1 [0.2, 0.5], 0 -> 2 [0.5, 0.8]; 1 -> 1 [0.6, 0.9], 1 -> 3 [0.1, 0.4]; 2 and 3 absorbing.
    Labels: a = {0, 1}, b = {3}."""
    return IMDP.from_dict(
        {0: {"t": {1: (0.2, 0.5), 2: (0.5, 0.8)}}, 1: {"t": {1: (0.6, 0.9), 3: (0.1, 0.4)}},
         2: {"t": {2: 1.0}}, 3: {"t": {3: 1.0}}},
        labels={"a": [0, 1], "b": [3]},
    )


@pytest.mark.parametrize(
    "query, lower, upper",
    [
        # X a: the next state is 1
        ('Pmax=? [X "a"]', 0.2, 0.5),
        # G a: stay in {0, 1} forever: from 1 the exit [0.1, 0.4] happens almost surely: 0
        ('Pmax=? [G "a"]', 0.0, 0.0),
        # G<=2 a: 0 -> 1 -> 1: p01 * p11
        ('Pmax=? [G<=2 "a"]', 0.2 * 0.6, 0.5 * 0.9),
        # a W b = a U b here (G a has probability 0): 0 -> 1, then eventually 3
        ('Pmax=? ["a" W "b"]', 0.2, 0.5),
        # b R a = G a or a U (a & b): a & b is empty, so G a: 0; bounded: G<=2 a
        ('Pmax=? ["b" R "a"]', 0.0, 0.0),
        ('Pmax=? ["b" R<=2 "a"]', 0.2 * 0.6, 0.5 * 0.9),
        # !b W<=1 ... : G<=1 !b or !b U<=1 b; 3 is two steps away: 1
        ('Pmax=? [!"b" W<=1 "b"]', 1.0, 1.0),
        ('Pmin=? [G !"b"]', 0.5, 0.8),
    ],
)
def test_pctl_operators_on_a_hand_worked_idtmc(query, lower, upper):
    result = check_model(idtmc(), query, precision=1e-10)
    assert (result.lower, result.upper) == pytest.approx((lower, upper), abs=1e-9)
    assert result.error_bound is not None and result.error_bound <= 1e-9


def test_bound_queries(capsys):
    model = idtmc()
    result = check_model(model, 'P>=0.5 [G !"b"]')
    assert result.satisfied is True and not result.certain  # the value is the threshold: within its error
    result = check_model(model, 'P>=0.4 [G !"b"]')
    assert result.satisfied is True and result.certain
    assert result.satisfying.tolist() == [True, False, True, False]  # lower G !b: 0.5, 0, 1, 0
    result = check_model(model, 'P<0.5 [F "b"]')
    assert result.satisfied is False  # upper 0.5 is not < 0.5
    data = result.to_json()  # upper F b: 0.5, 1, 0, 1
    assert data["satisfied"] is False and data["satisfying_states"] == [2]


# ---------------------------------------------------------------------- against Storm
@pytest.mark.parametrize("maximize, nature", COMBOS)
def test_new_operators_agree_with_storm_on_random_imdps(maximize, nature):
    pytest.importorskip("stormpy")
    opt = "max" if maximize else "min"
    for seed in range(2):
        m = random_imdp(120, choices=3, successors=3, exits=0.05, seed=seed)
        rng = np.random.default_rng(seed)
        m = m.with_labels({"a": rng.random(m.num_states) < 0.7})
        for path in ('X "a"', 'G !"trap"', 'G<=5 "a"', '"a" W "goal"', '"goal" R "a"', '"a" W<=4 "goal"'):
            result = check_model(m, f"P{opt}{nature}=? [{path}]", engine="both")
            assert result.agrees, (path, result.max_rel_diff, result.comparison)
            assert result.max_rel_diff <= 2e-6


def test_old_small_value_disagreement_is_flagged(monkeypatch):
    """A Storm value 98 % off a 2.6e-10 probability is a disagreement, although absolutely 2.6e-10 apart."""
    pytest.importorskip("stormpy")
    from bmdp_mc.solvers import storm

    model, _, _ = brp_like(chunks=4, retries=2, loss=Fraction(1, 1000))
    real = storm.solve_natures

    def shrunk(*args, **kwargs):
        return tuple(dataclasses.replace(s, values=np.where(s.values < 0.5, s.values * 0.02, s.values))
                     for s in real(*args, **kwargs))

    result = check_model(model, 'P=? [F "error"]', engine="both")
    assert result.agrees and result.max_rel_diff <= 2e-6
    monkeypatch.setattr(storm, "solve_natures", shrunk)
    result = check_model(model, 'P=? [F "error"]', engine="both")
    assert abs(result.storm_lower - result.lower) < 1e-8 and result.agrees is False


def test_old_small_value_disagreement_exits_1(tmp_path, monkeypatch, capsys):
    """The command line: Storm's 2.56e-10 against the old native 4.0e-12 of brp-32-2-intervals.pm (issue 18)
    is a disagreement, exit status 1, with the relative tolerance named; the values reported are native."""
    pytest.importorskip("stormpy")
    from bmdp_mc.io.drn import write_drn
    from bmdp_mc.solvers import storm

    model, _, _ = brp_like(chunks=4, retries=2, loss=Fraction(1, 1000))
    path = tmp_path / "brp.drn"
    write_drn(model, path)
    real = storm.solve_natures
    assert main(["check", str(path), 'P=? [F "error"]', "--engine", "both", "--json"]) == 0
    agreed = json.loads(capsys.readouterr().out)
    assert agreed["agrees"] is True and agreed["error_bound"] <= 1e-6 * agreed["lower"]

    def old(*args, **kwargs):  # Storm's answer scaled as 3.9997e-12 / 2.5596e-10 (the old native error)
        ratio = 3.9997e-12 / 2.5596e-10
        return tuple(dataclasses.replace(s, values=np.where(s.values < 0.5, s.values * ratio, s.values))
                     for s in real(*args, **kwargs))

    monkeypatch.setattr(storm, "solve_natures", old)
    assert main(["check", str(path), 'P=? [F "error"]', "--engine", "both"]) == 1
    out = capsys.readouterr().out
    assert "DISAGREE" in out and "tolerance 2e-06 relative" in out


def external_model(relative: str) -> Path | None:
    """A file of the external test suites (``BMDP_MC_EXTERNAL_MODELS``, as in test_export_external), if there."""
    import os

    for folder in os.environ.get("BMDP_MC_EXTERNAL_MODELS", "").split(os.pathsep):
        # the folder holding idtmc/, or idtmc/ itself (as docs/formats.md sets it for test_export_external)
        for base in (Path(folder), Path(folder).parent) if folder else ():
            if (base / relative).is_file():
                return base / relative
    return None


def test_storms_brp_32_2_intervals_small_error_probability(capsys):
    """Storm's idtmc/brp-32-2-intervals.pm, Pmin [F "error"]: PRISM 4.8.1 and Storm give 2.5596e-10 (the old
    absolute stopping rule gave 3.9997e-12); certified to 1e-6 relative and agreeing with Storm."""
    path = external_model("idtmc/brp-32-2-intervals.pm")
    if path is None:
        pytest.skip("BMDP_MC_EXTERNAL_MODELS has no idtmc/brp-32-2-intervals.pm")
    pytest.importorskip("stormpy")
    assert main(["check", str(path), 'Pmin=? [F "error"]', "--engine", "both", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["lower"] == pytest.approx(2.5596e-10, rel=1e-4) and result["agrees"] is True
    assert result["max_rel_diff"] <= 2e-6


# ---------------------------------------------------------------------- formulas, files
MODEL = """dtmc
const int K = 2;
formula near = s<K & s!=0;
formula close = near | s=K;
module m
  s : [0..3] init 0;
  [] s<3 -> [0.4,0.6]:(s'=s+1) + [0.4,0.6]:(s'=0);
  [] s=3 -> 1:(s'=3);
endmodule
label "done" = s=3;
"""


def test_prism_formula_definitions_in_queries_and_props(tmp_path, capsys):
    pytest.importorskip("stormpy")
    path = tmp_path / "m.prism"
    path.write_text(MODEL)
    expanded = bmdp_mc.check(path, "Pmax=? [F (s<2 & s!=0) | s=2]")
    via_formula = bmdp_mc.check(path, "Pmax=? [F close]")
    assert (via_formula.lower, via_formula.upper) == (expanded.lower, expanded.upper)
    props = tmp_path / "m.props"
    props.write_text('formula far = s=3;\n"f": Pmin=? [ F far ];\n"g": Pmax=? [ !near U "done" ];\nP>=0.1 [ X near ];\n')
    status = main(["check", str(path), str(props), "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert status == 0 and [r.get("name") for r in rows] == ["f", "g", None]
    assert rows[0]["lower"] == pytest.approx(1.0) and rows[2]["satisfied"] is True
    assert all("error_bound" in r and r["precision_mode"] == "relative" for r in rows)


def test_cli_precision_flags(tmp_path, capsys):
    model, _, _ = brp_like(chunks=4, retries=2, loss=Fraction(1, 1000))
    from bmdp_mc.io.explicit import write_explicit

    path = tmp_path / "brp.tra"
    write_explicit(model, path)
    status = main(["check", str(path), 'P=? [F "error"]', "--precision", "1e-9", "--absolute", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert status == 0 and data["precision"] == 1e-9 and data["precision_mode"] == "absolute"
    assert data["error_bound"] <= 1e-9
    with pytest.raises(SystemExit):
        main(["check", str(path), 'P=? [F "error"]', "--precision", "-1"])


def find_prism() -> Path | None:
    """PRISM 4.8.1: ``$BMDP_MC_PRISM``, ``prism`` on the PATH, or ``shared/tools`` beside the repository (or its
    worktree folder)."""
    import os
    import shutil

    repo = Path(__file__).resolve().parents[1]
    found = [os.environ.get("BMDP_MC_PRISM"), shutil.which("prism")]
    found += [str(up / "shared" / "tools" / "prism-4.8.1" / "bin" / "prism") for up in repo.parents[:2]]
    return next((Path(p) for p in found if p and Path(p).exists()), None)


PRISM = find_prism()
IDTMC_PRISM = """dtmc
module m
  s : [0..3] init 0;
  [] s=0 -> [0.2,0.5]:(s'=1) + [0.5,0.8]:(s'=2);
  [] s=1 -> [0.6,0.9]:(s'=1) + [0.1,0.4]:(s'=3);
  [] s=2 -> 1:(s'=2);
  [] s=3 -> 1:(s'=3);
endmodule
label "a" = s=0 | s=1;
label "b" = s=3;
"""
PCTL_PROPS = [
    'Pmax=? [ X "a" ]', 'Pmin=? [ X "a" ]', 'Pmax=? [ G<=2 "a" ]', 'Pmin=? [ G<=2 "a" ]', 'Pmin=? [ G !"b" ]',
    'Pmax=? [ G !"b" ]', 'Pmax=? [ "a" W "b" ]', 'Pmin=? [ "a" W "b" ]', 'Pmax=? [ "b" R<=2 "a" ]',
    'Pmin=? [ "a" R "b" ]', 'Pmax=? [ !"b" W<=1 "b" ]',
]


def prism_results(model: Path, props: Path) -> list[float]:
    """PRISM 4.8.1's values of every property in ``props`` (skips the test where PRISM or Java is missing)."""
    import shutil
    import subprocess

    if PRISM is None or shutil.which("java") is None:
        pytest.skip("PRISM 4.8.1 or Java is not installed")
    run = subprocess.run([str(PRISM), str(model), str(props)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:]
    return [float(line.split()[1]) for line in run.stdout.splitlines() if line.startswith("Result:")]


def test_pctl_operators_against_prism(tmp_path):
    """X, G, G<=k, W, R, W<=k on an interval DTMC: PRISM 4.8.1 (Storm has no W or R path formulas)."""
    model, props = tmp_path / "idtmc.prism", tmp_path / "q.props"
    model.write_text(IDTMC_PRISM)
    props.write_text("".join(f"{p};\n" for p in PCTL_PROPS))
    expected = prism_results(model, props)
    assert len(expected) == len(PCTL_PROPS)
    ours = bmdp_mc.check_file(model, props)
    for result, want in zip(ours, expected):
        assert result.value == pytest.approx(want, rel=1e-6, abs=1e-12), result.property.text
