"""Exports round-trip: Storm reads back PRISM-language, DRN and UMB files, our readers the explicit and
bmdp-tool ones; states, choices, intervals (bit for bit), actions, labels and initial state must match,
and Storm's values on the exported file must equal the native solver's on the original model."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bmdp_mc
from bmdp_mc import IMDP
from bmdp_mc.io import FORMATS, ExportError, export, read_bmdp_tool, read_explicit
from bmdp_mc.io.stormpy_models import read_drn, read_prism, read_umb
from bmdp_mc.solvers._random import random_imdp

pytest.importorskip("stormpy")

BUILTIN = ("init", "deadlock")


def small_model() -> IMDP:
    """Four states, initial state 2, dyadic bounds (short decimals every parser reads exactly)."""
    return IMDP.from_dict(
        {
            0: {"stay": {0: 1.0}},
            1: {"stay": {1: 1.0}},
            2: {"left": {0: (0.25, 0.75), 2: (0.25, 0.75)}, "right": {1: (0.5, 0.625), 3: (0.375, 0.5)}},
            3: {"left": {2: (0.125, 1.0), 0: (0.0, 0.875)}, "up": {1: (0.0625, 0.9375), 3: (0.0625, 0.9375)}},
        },
        labels={"goal": [0], "trap": [1], "start_area": [2, 3], "nowhere": []},
        initial=2,
    )


def dyadic(model: IMDP, grid: int = 64) -> IMDP:
    """``model`` with bounds rounded outward to multiples of ``1/grid`` (still a valid IMDP)."""
    return model.replace(lower=np.floor(model.lower * grid) / grid, upper=np.ceil(model.upper * grid) / grid)


def write(model: IMDP, tmp_path, fmt: str, *, suffix: str | None = None, **kwargs):
    suffix = suffix or {"prism": ".prism", "explicit": ".tra", "drn": ".drn", "umb": ".umb", "bmdp-tool": ".txt"}[fmt]
    path = tmp_path / f"model{suffix}"
    export(model, path, fmt, **kwargs)
    return path


def read(fmt: str, path, **kwargs) -> IMDP:
    readers = {"prism": read_prism, "explicit": read_explicit, "drn": read_drn, "umb": read_umb,
               "bmdp-tool": read_bmdp_tool}
    return readers[fmt](path, **kwargs)


def choice_names(model: IMDP) -> list[str]:
    return [model.action_names[a] for a in model.choice_actions]


def assert_same(original: IMDP, loaded: IMDP, *, actions: bool = True, empty_labels: bool = True) -> None:
    """Same states, choices, successors, bit-identical bounds, actions, labels and initial state.

    ``empty_labels=False``: labels of no state are not expected back (DRN only names labels on states).
    """
    for name in ("choice_offsets", "branch_offsets", "successors"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(original, name), err_msg=name)
    assert loaded.lower.tobytes() == original.lower.tobytes()
    assert loaded.upper.tobytes() == original.upper.tobytes()
    if actions:
        assert choice_names(loaded) == choice_names(original)
    assert loaded.initial == original.initial
    if "init" in loaded.labels:
        assert np.flatnonzero(loaded.labels["init"]).tolist() == [original.initial]
    assert not loaded.labels.get("deadlock", np.zeros(1, bool)).any()
    mine = {k: v.tolist() for k, v in loaded.labels.items() if k not in BUILTIN}
    assert mine == {k: v.tolist() for k, v in original.labels.items() if empty_labels or v.any()}


def reachable(model: IMDP, start: int) -> np.ndarray:
    seen = np.zeros(model.num_states, dtype=bool)
    seen[start] = True
    frontier = [start]
    while frontier:
        s = frontier.pop()
        for c in range(model.choice_offsets[s], model.choice_offsets[s + 1]):
            b0, b1 = model.branch_offsets[c], model.branch_offsets[c + 1]
            for t in model.successors[b0:b1][model.upper[b0:b1] > 0]:
                if not seen[t]:
                    seen[t] = True
                    frontier.append(int(t))
    return seen


def renumbered(loaded: IMDP) -> dict:
    """Storm's PRISM build as ``{original state: {action: {original successor: (lo, hi)}}}``."""
    s = loaded.state_values["s"]
    return {int(s[i]): {a: {int(s[t]): v for t, v in d.items()} for a, d in acts.items()}
            for i, acts in loaded.to_dict().items()}


# ---------------------------------------------------------------------- exact round trips
@pytest.mark.parametrize("fmt", ["explicit", "drn", "umb"])
@pytest.mark.parametrize("which", ["small", "random"])
def test_round_trip_keeps_everything(tmp_path, fmt, which):
    model = small_model() if which == "small" else random_imdp(400, seed=3, zero_fraction=0.2, point_fraction=0.2)
    assert_same(model, read(fmt, write(model, tmp_path, fmt)), empty_labels=fmt != "drn")


@pytest.mark.parametrize("pad", [False, True])
def test_bmdp_tool_round_trip(tmp_path, pad):
    model = random_imdp(300, seed=5, zero_fraction=0.2)
    path = write(model, tmp_path, "bmdp-tool", pad_actions=pad)
    loaded = read_bmdp_tool(path, terminal_label="goal")
    head = path.read_text().split("\n")[:3]
    counts = np.diff(model.choice_offsets)
    assert head == [str(model.num_states), str(counts.max()), str(model.labels["goal"].sum())]
    if not pad:
        assert_same(model.replace(labels={"goal": model.labels["goal"]}), loaded, actions=False)
        local = np.arange(model.num_choices) - np.repeat(model.choice_offsets[:-1], counts)
        assert choice_names(loaded) == [str(i) for i in local]
    else:  # every state has max-count actions, the missing ones copies of the state's last choice
        k = int(counts.max())
        for s in range(model.num_states):
            own = [branches(model, c) for c in range(model.choice_offsets[s], model.choice_offsets[s + 1])]
            got = [branches(loaded, c) for c in range(loaded.choice_offsets[s], loaded.choice_offsets[s + 1])]
            assert got == own + [own[-1]] * (k - len(own))


def branches(model: IMDP, c: int) -> list[tuple[int, float, float]]:
    b = slice(model.branch_offsets[c], model.branch_offsets[c + 1])
    return list(zip(model.successors[b].tolist(), model.lower[b].tolist(), model.upper[b].tolist()))


def test_prism_round_trip_through_storm(tmp_path):
    """Storm renumbers states (exploration order; ``s`` keeps ours) and drops unreachable ones."""
    model = dyadic(random_imdp(120, seed=7, choices=3, successors=3))
    loaded = read_prism(write(model, tmp_path, "prism"))
    keep = np.flatnonzero(reachable(model, model.initial))
    assert sorted(loaded.state_values["s"].tolist()) == keep.tolist()
    assert loaded.state_values["s"][loaded.initial] == model.initial
    original = model.to_dict()
    assert renumbered(loaded) == {int(s): original[int(s)] for s in keep}
    s = loaded.state_values["s"]
    for name, mask in model.labels.items():
        assert sorted(s[loaded.labels[name]].tolist()) == np.flatnonzero(mask & reachable(model, model.initial)).tolist()


def test_prism_small_model_exactly(tmp_path):
    model = small_model()
    loaded = read_prism(write(model, tmp_path, "prism"))
    assert renumbered(loaded) == model.to_dict()
    s = loaded.state_values["s"]
    assert s[loaded.initial] == 2
    assert {k: sorted(s[v].tolist()) for k, v in loaded.labels.items() if k not in BUILTIN} == {
        k: np.flatnonzero(v).tolist() for k, v in model.labels.items()}


def test_prism_literals_are_repr_exact(tmp_path):
    """Every number in the file reads back (correctly rounded, as PRISM does) as the model's double."""
    model = random_imdp(200, seed=11)
    text = write(model, tmp_path, "prism").read_text()
    pairs = re.findall(r"\[([^,\]]+),([^\]]+)\]:\(s'=(\d+)\)", text)
    assert len(pairs) == model.num_transitions
    lo, hi, succ = zip(*pairs)
    assert np.array(lo, dtype=float).tobytes() == model.lower.tobytes()
    assert np.array(hi, dtype=float).tobytes() == model.upper.tobytes()
    assert list(map(int, succ)) == model.successors.tolist()


def test_prism_labels_use_ranges(tmp_path):
    model = small_model().with_labels({"block": np.array([False, True, True, True])})
    text = write(model, tmp_path, "prism").read_text()
    assert 'label "block" = (s>=1 & s<=3);' in text
    assert 'label "start_area" = (s>=2 & s<=3);' in text
    assert 'label "nowhere" = false;' in text
    assert "s : [0..3] init 2;" in text


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(min_value=0.0, max_value=1.0, allow_subnormal=True), min_size=1, max_size=20))
def test_any_double_survives(tmp_path_factory, values):
    """Subnormals, 1 - tiny, 17-digit values: explicit, bmdp-tool and DRN give back the same bits."""
    tmp = tmp_path_factory.mktemp("dbl")
    n = len(values) + 1
    dist = {i: {"a": {0: (0.0, 1.0), i: (v, 1.0)}} for i, v in enumerate(values, start=1)}
    model = IMDP.from_dict({0: {"a": {0: 1.0}}, **dist}, labels={"goal": [0]})
    assert model.num_states == n
    for fmt in ("explicit", "bmdp-tool", "drn"):
        loaded = read(fmt, write(model, tmp, fmt))
        assert loaded.lower.tobytes() == model.lower.tobytes(), fmt
        assert loaded.upper.tobytes() == model.upper.tobytes(), fmt


# ---------------------------------------------------------------------- values through Storm
@pytest.mark.parametrize("fmt", ["prism", "drn", "umb", "explicit", "bmdp-tool"])
@pytest.mark.parametrize("prop", ['Pmax=? [F "goal"]', 'Pmax=? [!"trap" U "goal"]', 'Pmin=? [F<=6 "goal"]'])
def test_values_of_the_exported_file(tmp_path, fmt, prop):
    """Storm on the file read back (native for the two formats Storm cannot read) = native on the model."""
    model = random_imdp(60 if fmt == "prism" else 500, seed=13, choices=3, successors=3)
    if fmt == "bmdp-tool":
        model = model.replace(labels={"goal": model.labels["goal"]})
        prop = prop.replace('!"trap" U ', "F ")
    path = write(model, tmp_path, fmt, suffix=".bmdp" if fmt == "bmdp-tool" else None)  # check's extension
    engine = "storm" if fmt in ("prism", "drn", "umb") else "native"
    got = bmdp_mc.check(path, prop, engine=engine)
    want = bmdp_mc.check(model, prop, engine="native")
    assert got.states <= model.num_states
    assert abs(got.lower - want.lower) <= 1e-6 and abs(got.upper - want.upper) <= 1e-6
    assert 0.0 < want.upper or prop.startswith("Pmin")  # the comparison is not vacuous


# ---------------------------------------------------------------------- built-in labels
@pytest.mark.parametrize("fmt", ["prism", "explicit", "drn", "umb"])
def test_builtin_labels_are_left_to_the_formats(tmp_path, caplog, fmt):
    """Storm's ``init`` (the initial state) and an empty ``deadlock`` are no user labels: nothing is renamed."""
    model = small_model().with_labels({"init": np.arange(4) == 2, "deadlock": np.zeros(4, bool)})
    path = write(model, tmp_path, fmt)
    assert not [r for r in caplog.records if "renamed" in r.getMessage()]
    if fmt != "prism":
        assert_same(small_model(), read(fmt, path), empty_labels=fmt != "drn")


def test_deadlock_label_in_umb(tmp_path):
    """A non-empty ``deadlock`` (Storm marks the states whose deadlock it fixed) is an ordinary UMB label,
    as in Storm's own UMB export."""
    model = small_model().with_labels({"deadlock": np.arange(4) == 1})
    assert read_umb(write(model, tmp_path, "umb")).labels["deadlock"].tolist() == [False, True, False, False]


def test_explicit_unnamed_choices_are_named_by_position(tmp_path):
    (tmp_path / "m.tra").write_text("2 3 3\n0 0 1 [1,1]\n0 1 0 [1,1]\n1 0 1 [1,1] stay\n")
    loaded = read_explicit(tmp_path / "m.tra")
    assert choice_names(loaded) == ["c0", "c1", "stay"]


def test_umb_label_identifiers(tmp_path):
    """UMB identifiers allow [0-9a-z_-] only: Storm reads the exact names from the aliases."""
    model = small_model().with_labels({"Shelf A": np.arange(4) == 3, "shelf_a": np.arange(4) == 0})
    loaded = read_umb(write(model, tmp_path, "umb"))
    assert loaded.labels["Shelf A"].tolist() == [False, False, False, True]
    assert loaded.labels["shelf_a"].tolist() == [True, False, False, False]


def test_explicit_file_layout(tmp_path):
    model = small_model()
    written = export(model, tmp_path / "m", "explicit")
    assert [p.name for p in written] == ["m.tra", "m.lab", "m.sta"]
    tra = (tmp_path / "m.tra").read_text().splitlines()
    assert tra[0] == f"{model.num_states} {model.num_choices} {model.num_transitions}"
    assert tra[1] == "0 0 0 [1.0,1.0] stay"
    assert all(re.fullmatch(r"\d+ \d+ \d+ \[[^ ,]+,[^ ,]+\] \w+", line) for line in tra[1:])
    lab = (tmp_path / "m.lab").read_text().splitlines()
    assert lab[0] == '0="init" 1="goal" 2="trap" 3="start_area" 4="nowhere"'
    assert lab[1:] == ["0: 1", "1: 2", "2: 0 3", "3: 3"]
    assert (tmp_path / "m.sta").read_text().splitlines() == ["(s)", "0:(0)", "1:(1)", "2:(2)", "3:(3)"]


def test_unknown_format(tmp_path):
    with pytest.raises(ExportError, match="choose one of: " + ", ".join(FORMATS)):
        export(small_model(), tmp_path / "x", "jani")


# ---------------------------------------------------------------------- readers on bad files
@pytest.mark.parametrize("tra, message", [
    ("2 2 3\n0 0 1 [1.0,1.0] a\n1 0 1 [1.0,1.0] a\n", "3 transitions, the file has 2 lines"),
    ("2 2 2\n1 0 1 [1.0,1.0] a\n0 0 1 [1.0,1.0] a\n", "not sorted"),
    ("2 2 2\n0 0 1 [1.0,x] a\n1 0 1 [1.0,1.0] a\n", "malformed number"),
    ("2 2 2\n0 0 1 1.0 a\n1 0 1 [1.0,1.0] a\n", "line 2: expected"),
    ("2 3 3\n0 0 1 [1.0,1.0] a\n0 2 1 [1.0,1.0] b\n1 0 1 [1.0,1.0] a\n", "numbered 0, 1"),
    ("2 2 2\n0 0 1 [0.5,0.5] a\n1 0 1 [1.0,1.0] a\n", "upper bounds sum to 0.5"),
    ("states\n", "line 1 must be"),
])
def test_read_explicit_errors(tmp_path, tra, message):
    (tmp_path / "bad.tra").write_text(tra)
    with pytest.raises(bmdp_mc.errors.ModelLoadError, match=re.escape(message)) as exc:
        read_explicit(tmp_path / "bad.tra")
    assert "bad.tra" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("text, message", [
    ("2\n1\n1\n1\n0 0 1 1.0\n1 0 1 1.0 1.0\n", "5 fields"),
    ("2\n2\n1\n1\n0 1 1 1.0 1.0\n1 0 1 1.0 1.0\n", "numbered 0, 1"),
    ("2\n1\n1\n5\n0 0 1 1.0 1.0\n1 0 1 1.0 1.0\n", "terminal state outside"),
    ("2\n1\n1\n1\n1 0 1 1.0 1.0\n0 0 1 1.0 1.0\n", "not sorted"),
    ("2\n1\n1\n1\n0 0 1 1.0 1.0\n", "state 1 has no choice"),
])
def test_read_bmdp_tool_errors(tmp_path, text, message):
    (tmp_path / "bad.txt").write_text(text)
    with pytest.raises(bmdp_mc.errors.ModelLoadError, match=re.escape(message)):
        read_bmdp_tool(tmp_path / "bad.txt")


def test_bmdp_tool_terminal_label(tmp_path):
    model = small_model()
    both = model.with_labels({"accept": np.arange(4) == 3})
    export(both, tmp_path / "a.txt", "bmdp-tool")  # accept wins over goal
    assert (tmp_path / "a.txt").read_text().split("\n")[2:4] == ["1", "3"]
    export(both, tmp_path / "g.txt", "bmdp-tool", terminal_label="goal")
    assert (tmp_path / "g.txt").read_text().split("\n")[2:4] == ["1", "0"]
    unlabelled = model.replace(labels={"trap": model.labels["trap"]})
    with pytest.raises(ExportError, match="no 'accept' or 'goal' label.*its labels are: trap"):
        export(unlabelled, tmp_path / "u.txt", "bmdp-tool")
