"""Models read through stormpy: PRISM-language, DRN and UMB files, and stormpy models in memory.

Every model becomes an :class:`~bmdp_mc.imdp.IMDP`. Plain probabilities become degenerate intervals
``[p, p]``; a DTMC becomes an IMDP with one choice per state. What is kept:

* all state labels Storm knows, including PRISM's built-in ``init`` and ``deadlock``;
* action names: a choice's label (several labels joined with ``+``), and for an unlabelled choice
  (PRISM's ``[]`` command, DRN's ``__NOLABEL__``) the name ``c<i>``, ``i`` being the choice's local index
  within its state, so the choices of a state stay distinguishable;
* the initial state (exactly one is required);
* state valuations (PRISM variables; booleans as 0/1), when the file provides them.

The transition structure is read in bulk: stormpy offers no array view of its sparse matrix and walking
it entry by entry costs ~5 us per transition, so the model is written with Storm's own UMB exporter to
a temporary uncompressed archive whose arrays numpy reads directly.
"""

from __future__ import annotations

import json
import os
import re
import tarfile
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

from ..errors import InvalidModelError, ModelLoadError
from ..imdp import IMDP, Rewards
from ..textfile import read_text
from .prescan import check_drn_text, check_prism_text

__all__ = ["import_stormpy", "on_big_stack", "condense", "read_prism", "read_prism_with_constants", "read_drn", "read_umb", "from_storm"]


def import_stormpy():
    """The stormpy module, with Storm's logging switched off (Storm logs to stdout; errors arrive as exceptions)."""
    import stormpy as sp

    sp.developer.set_log_level(sp.developer.LogLevel.OFF)
    return sp


#: Stack of the thread that runs Storm's parsers and builders. Storm's expression parser recurses once
#: per nesting level and operator and overflows the default 8 MiB stack (killing the process with
#: SIGSEGV) at about 1,500 nested parentheses or 30,000 chained sums; with this stack (address space,
#: not memory, until used) 100,000 nested parentheses parse.
STORM_STACK = 1 << 30


def on_big_stack(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` in a thread with a :data:`STORM_STACK`-byte stack; returns its result or
    raises its exception."""
    outcome: list = []

    def target() -> None:
        try:
            outcome.append((True, fn(*args, **kwargs)))
        except BaseException as exc:  # handed to the calling thread
            outcome.append((False, exc))

    previous = threading.stack_size(STORM_STACK)
    try:
        thread = threading.Thread(target=target, name="storm", daemon=True)
        thread.start()
    finally:
        threading.stack_size(previous)
    thread.join()
    ok, value = outcome[0]
    if not ok:
        raise value
    return value


def read_prism(path: str | os.PathLike, constants: Mapping[str, object] | None = None) -> IMDP:
    """Read a PRISM-language model (``mdp`` or ``dtmc``, interval ``[l,u]`` or plain updates).

    ``constants`` define the model's undefined constants (``const double delta;``); names the model
    does not declare as undefined constants are ignored (they may be meant for the properties).
    """
    return read_prism_with_constants(path, constants)[0]


def read_prism_with_constants(
    path: str | os.PathLike, constants: Mapping[str, object] | None = None
) -> tuple[IMDP, dict[str, object]]:
    """:func:`read_prism`, plus the values of all the model's constants (given and defined in the file)."""
    sp = import_stormpy()
    with _storm_errors(path):
        text = read_text(path, error=ModelLoadError, kind="a PRISM-language text file")
        check_prism_text(text, str(path), constants)
        program = _parse_prism(sp, path, text)
        undefined = [c.name for c in program.constants if not c.defined]
        given = {name: value for name, value in (constants or {}).items() if name in undefined}
        # PRISM reads -const e=0 for a double constant as 0.0; Storm refuses an integer there
        doubles = {c.name for c in program.constants if not c.defined and c.expression_variable.has_rational_type()}
        given = {name: float(value) if name in doubles and type(value) is int else value for name, value in given.items()}
        missing = [name for name in undefined if name not in given]
        if missing:
            raise ModelLoadError(
                f"{path}: undefined constant{'s' if len(missing) > 1 else ''} {', '.join(missing)}: "
                f"give {'them' if len(missing) > 1 else 'it'} with --const {missing[0]}=... (constants={{{missing[0]!r}: ...}})"
            )
        if given:
            program, _ = on_big_stack(sp.instantiate_constants, program, given)
        values = {**{c.name: _constant(c) for c in program.constants}, **given}
        options = sp.BuilderOptions()
        options.set_build_all_labels()
        options.set_build_choice_labels()
        options.set_build_state_valuations()
        options.set_build_all_reward_models()
        model = on_big_stack(sp.build_model[sp.Interval], program, options=options)
    return from_storm(model, source=path), values


def _parse_prism(sp, path: str | os.PathLike, text: str):
    """Storm's program of the PRISM file ``path``; where Storm refuses what PRISM accepts (the model type
    after the constants, a constant used before its declaration), the text rewritten by
    :func:`~bmdp_mc.io.prism_text.storm_compatible` (same lines), else Storm's error."""
    from stormpy.exceptions import StormError

    from .prism_text import storm_compatible

    try:
        return on_big_stack(sp.parse_prism_program, str(path))
    except (RuntimeError, StormError):
        rewritten = storm_compatible(text)
        if rewritten == text:
            raise
    with tempfile.TemporaryDirectory(prefix="bmdp_mc_") as tmp:
        copy = Path(tmp) / Path(path).name
        copy.write_text(rewritten)
        try:
            return on_big_stack(sp.parse_prism_program, str(copy))
        except (RuntimeError, StormError):
            pass
    return on_big_stack(sp.parse_prism_program, str(path))  # the original's error


def _constant(constant) -> object:
    expr = constant.definition
    if expr.has_boolean_type():
        return bool(expr.evaluate_as_bool())
    if expr.has_integer_type():
        return int(expr.evaluate_as_int())
    return float(expr.evaluate_as_double())


def read_drn(path: str | os.PathLike) -> IMDP:
    """Read a DRN file (Storm's explicit format) of an MDP or DTMC with interval or plain probabilities.

    State lines may give the labels before the state rewards (``state 0 init [0]``), which Storm's
    current parser reads and stormpy 2.0's refuses; such a file is read with the rewards moved first.
    """
    from stormpy.exceptions import StormError

    sp = import_stormpy()
    options = sp.io.DirectEncodingParserOptions()
    options.build_choice_labeling = True
    with _storm_errors(path):
        text = read_text(path, error=ModelLoadError, kind="a DRN text file")
        check_drn_text(text, str(path))
        try:
            model = on_big_stack(sp.build_model_from_drn[sp.Interval], str(path), options=options)
        except (RuntimeError, StormError) as exc:
            rewritten = _DRN_LABELS_THEN_REWARDS.sub(r"\1 \3\2", text)
            if "among labels" not in str(exc) or rewritten == text:
                raise
            with tempfile.TemporaryDirectory(prefix="bmdp_mc_") as tmp:
                copy = Path(tmp) / Path(path).name
                copy.write_text(rewritten)
                model = on_big_stack(sp.build_model_from_drn[sp.Interval], str(copy), options=options)
    return from_storm(model, source=path)


#: A DRN state line with its labels before its rewards (``state 0 init [0]``, as in Storm's own
#: ``idtmc/tiny-03.drn``, which Storm's current parser reads); Storm 2.0's parser wants ``state 0 [0] init``.
_DRN_LABELS_THEN_REWARDS = re.compile(r"^(state[ \t]+\d+)((?:[ \t]+[^\s\[]+)+)[ \t]+(\[[^\]\n]*\])[ \t]*$", re.M)


def read_umb(path: str | os.PathLike) -> IMDP:
    """Read a UMB archive (the unified Markov binary format) of an MDP or DTMC."""
    sp = import_stormpy()
    options = sp.io.UmbImportOptions()
    options.build_choice_labeling = True
    options.build_state_valuations = True
    with _storm_errors(path):
        model = on_big_stack(sp.build_model_from_umb, str(path), options=options)
    return from_storm(model, source=path)


def from_storm(model, *, source: str | os.PathLike = "stormpy model") -> IMDP:
    """Convert a sparse stormpy MDP or DTMC (float or interval values) to an :class:`IMDP`."""
    sp = import_stormpy()
    if model.model_type not in (sp.models.ModelType.MDP, sp.models.ModelType.DTMC):
        raise ModelLoadError(f"{source}: {model.model_type.name} models are not supported (only MDPs and DTMCs)")
    initial = list(model.initial_states)
    if len(initial) != 1:
        raise ModelLoadError(f"{source}: the model has {len(initial)} initial states; exactly one is needed")
    (choice_offsets, branch_offsets, successors, lower, upper), rewards = _transitions(model, source)
    n = model.nr_states
    labels = {name: _mask(model.labeling.get_states(name), n) for name in sorted(model.labeling.get_labels())}
    action_names, choice_actions = _actions(model, choice_offsets)
    try:
        return IMDP(
            choice_offsets=choice_offsets,
            branch_offsets=branch_offsets,
            successors=successors,
            lower=lower,
            upper=upper,
            action_names=action_names,
            choice_actions=choice_actions,
            labels=labels,
            initial=initial[0],
            state_values=_valuations(model),
            rewards=rewards,
        )
    except InvalidModelError as exc:
        raise ModelLoadError(f"{source}: {exc}") from None


# ---------------------------------------------------------------------- conversion pieces
def _transitions(model, source) -> tuple[tuple[np.ndarray, ...], dict[str, Rewards]]:
    """CSR arrays (choice offsets, branch offsets, successors, lower, upper) and the reward structures,
    via Storm's UMB exporter."""
    sp = import_stormpy()
    options = sp.io.UmbExportOptions()
    options.compression = sp.io.CompressionMode.NO_COMPRESSION
    with tempfile.TemporaryDirectory(prefix="bmdp_mc_") as tmp:
        archive = Path(tmp) / "model.umb"
        sp.io.export_to_umb(model, archive, options=options)
        with tarfile.open(archive) as tar:
            files = {m.name: tar.extractfile(m).read() for m in tar.getmembers() if m.isfile()}
    system = json.loads(files["index.json"])["transition-system"]
    n, m = int(system["#states"]), int(system["#choices"])
    if "state-to-choices.bin" in files:
        choice_offsets = np.frombuffer(files["state-to-choices.bin"], dtype="<u8").astype(np.int64)
    else:  # DTMC: one choice per state
        choice_offsets = np.arange(n + 1, dtype=np.int64)
    branch_offsets = np.frombuffer(files["choice-to-branches.bin"], dtype="<u8").astype(np.int64)
    successors = np.frombuffer(files["branch-to-target.bin"], dtype="<u8").astype(np.int64)
    kind = system["branch-probability-type"]["type"]
    values = np.frombuffer(files["branch-to-probability.bin"], dtype="<f8")
    if kind == "double-interval":
        lower, upper = values[0::2].copy(), values[1::2].copy()
    elif kind == "double":
        lower, upper = values.copy(), values.copy()
    else:
        raise ModelLoadError(f"{source}: probabilities of type {kind!r} are not supported")
    if len(choice_offsets) != n + 1 or len(branch_offsets) != m + 1:
        raise ModelLoadError(f"{source}: Storm's UMB export has inconsistent sizes")
    rewards = _rewards(json.loads(files["index.json"]), files, source)
    return (choice_offsets, branch_offsets, successors, lower, upper), rewards


def _rewards(index: dict, files: dict[str, bytes], source) -> dict[str, Rewards]:
    """The reward structures of the UMB archive (state and choice rewards; point values only)."""
    out = {}
    for key, info in index.get("annotations", {}).get("rewards", {}).items():
        name = info.get("alias", key)
        if "branches" in info.get("applies-to", ()):
            raise ModelLoadError(f"{source}: reward structure {name!r} has transition rewards, which are not supported")
        parts = {}
        for part in ("states", "choices"):
            data = files.get(f"annotations/rewards/{key}/{part}/values.bin")
            if data is None:
                continue
            values = np.frombuffer(data, dtype="<f8")
            if info["type"]["type"] == "double-interval":
                lo, hi = values[0::2], values[1::2]
                if not np.array_equal(lo, hi):
                    raise ModelLoadError(f"{source}: reward structure {name!r} has interval-valued rewards, which are not supported")
                values = lo
            if np.any(values < 0) or not np.all(np.isfinite(values)):
                raise ModelLoadError(f"{source}: reward structure {name!r} has negative or non-finite rewards")
            parts[part] = values.copy()
        out[name] = Rewards(state=parts.get("states"), action=parts.get("choices"))
    return out


def _mask(bits, n: int) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[np.fromiter(bits, dtype=np.int64)] = True
    return mask


def _actions(model, choice_offsets: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Action names and the action of each choice (see the module docstring for unlabelled choices)."""
    m = model.nr_choices
    names = np.full(m, "", dtype=object)
    if model.has_choice_labeling():
        labeling = model.choice_labeling
        for label in sorted(labeling.get_labels()):
            chosen = np.fromiter(labeling.get_choices(label), dtype=np.int64)
            names[chosen] = np.where(names[chosen] == "", label, names[chosen] + "+" + label)
    unlabelled = np.flatnonzero(names == "")
    if len(unlabelled):
        state = np.searchsorted(choice_offsets, unlabelled, side="right") - 1
        names[unlabelled] = [f"c{i}" for i in (unlabelled - choice_offsets[state]).tolist()]
    action_names, choice_actions = np.unique(names.astype(str), return_inverse=True)
    return tuple(action_names.tolist()), choice_actions.astype(np.int64)


def _valuations(model) -> dict[str, np.ndarray]:
    if not model.has_state_valuations():
        return {}
    valuations = model.state_valuations
    out = {}
    for var in sorted(valuations.get_all_variables(), key=lambda v: v.name):
        if var.has_integer_type():
            out[var.name] = np.asarray(valuations.get_int64_values(var), dtype=np.int64)
        elif var.has_boolean_type():
            out[var.name] = _mask(valuations.get_boolean_values(var), model.nr_states).astype(np.int64)
    return out


@contextmanager
def _storm_errors(path: str | os.PathLike) -> Iterator[None]:
    """Turn Storm's exceptions while reading ``path`` into one-line :class:`ModelLoadError`s naming the file."""
    if not Path(path).exists():
        raise ModelLoadError(f"{path}: no such file")
    if not Path(path).is_file():
        raise ModelLoadError(f"{path}: not a file")
    from stormpy.exceptions import StormError

    try:
        yield
    except (RuntimeError, StormError) as exc:
        raise ModelLoadError(f"{path}: {condense(str(exc))}") from None


def condense(message: str) -> str:
    """Storm's multi-line error message on one line, without the exception class and the caret line."""
    lines = [line.strip() for line in message.splitlines()]
    text = " ".join(line for line in lines if line and set(line) != {"^"})
    text = re.sub(r"^\w+Exception:\s*", "", text)
    return re.sub(r"\s+", " ", text).rstrip(".") or "Storm could not read the file"
