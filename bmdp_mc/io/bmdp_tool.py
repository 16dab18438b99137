"""The bmdp-tool format, also read by IntervalMDP.jl's ``read_bmdp_tool_file`` (which wants a ``.txt`` name).

Layout: one number per line for ``num_states``, ``num_actions``, ``num_terminal``, then the terminal
state ids (one per line), then one ``src act dst lo hi`` line per transition, 0-based, sorted by source,
action and target. Terminal states are the states carrying the terminal label (``accept`` in a product,
``goal`` otherwise; see :func:`write_bmdp_tool`).

Actions are local choice indices: ``act`` is the position of the choice among its state's choices, and
``num_actions`` is the largest number of choices of any state. Action names and other labels are not
representable. A state with fewer choices is written with just its own choices, which bmdp-tool reads
but IntervalMDP.jl rejects (it wants every state to have every action); ``pad_actions=True`` repeats a
state's last choice up to ``num_actions``, which IntervalMDP.jl accepts and which changes no optimal
value (a duplicate choice adds no behaviour), but the file then has more choices than the model.

The format has no comments (every line is parsed as numbers), so the ``epsilon`` note goes to
``<path>.note``. Numbers are shortest round-trip decimals.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import write_files
from ..errors import InvalidModelError, ModelLoadError
from ..imdp import IMDP
from ._common import ExportError, float_strings, header_lines
from ..textfile import read_text

__all__ = ["write_bmdp_tool", "read_bmdp_tool", "terminal_label_of"]

#: Labels tried, in order, when no terminal label is given.
DEFAULT_TERMINAL_LABELS = ("accept", "goal")


def terminal_label_of(model: IMDP, terminal_label: str | None) -> str:
    """The label whose states are terminal: ``terminal_label``, else ``accept``, else ``goal``."""
    if terminal_label is not None:
        if terminal_label not in model.labels:
            known = ", ".join(sorted(model.labels)) or "none"
            raise ExportError(f"terminal label {terminal_label!r} is not a label of the model; its labels are: {known}")
        return terminal_label
    for name in DEFAULT_TERMINAL_LABELS:
        if name in model.labels:
            return name
    known = ", ".join(sorted(model.labels)) or "none"
    raise ExportError(f"the bmdp-tool format needs terminal states: the model has no 'accept' or 'goal' label "
                      f"(its labels are: {known}); name one with terminal_label / --terminal-label")


def write_bmdp_tool(
    model: IMDP,
    path: str | os.PathLike,
    *,
    terminal_label: str | None = None,
    pad_actions: bool = False,
    note: str | None = None,
) -> list[Path]:
    """Write ``model`` in bmdp-tool format (plus ``<path>.note`` when ``note`` is given); returns the paths.

    Parameters
    ----------
    terminal_label : label of the terminal states; default ``accept`` if the model has it, else ``goal``.
    pad_actions : repeat each state's last choice so that every state has ``num_actions`` actions.
    note : text for the note file (the format itself has no comments).
    """
    terminal = np.flatnonzero(model.labels[terminal_label_of(model, terminal_label)])
    counts = np.diff(model.choice_offsets)
    k = int(counts.max())
    if pad_actions:  # choice written for (s, a): the a-th choice of s, or its last one
        s = np.repeat(np.arange(model.num_states), k)
        a = np.tile(np.arange(k), model.num_states)
        written = model.choice_offsets[s] + np.minimum(a, counts[s] - 1)
    else:
        s = model.choice_state
        written = np.arange(model.num_choices)
        a = written - model.choice_offsets[s]
    bo = model.branch_offsets
    sizes = bo[written + 1] - bo[written]
    branch = np.repeat(bo[written] - np.r_[0, np.cumsum(sizes)[:-1]], sizes) + np.arange(int(sizes.sum()))
    lo, hi = float_strings(model.lower[branch], model.upper[branch])
    src, act = np.repeat(s, sizes).tolist(), np.repeat(a, sizes).tolist()
    lines = [str(model.num_states), str(k), str(len(terminal)), *map(str, terminal.tolist())]
    lines += [f"{x} {y} {d} {p} {q}" for x, y, d, p, q in zip(src, act, model.successors[branch].tolist(), lo, hi)]
    path = Path(path)
    files = {path: "\n".join(lines) + "\n"}
    if note:
        files[path.parent / (path.name + ".note")] = "\n".join(header_lines(model, note)) + "\n"
    return write_files(files)


def read_bmdp_tool(path: str | os.PathLike, *, terminal_label: str = "goal", initial: int = 0) -> IMDP:
    """Read a bmdp-tool file; terminal states get ``terminal_label``, actions are named ``"0"``, ``"1"``, ...

    The format has no initial state; ``initial`` is used (default state 0).
    """
    path = Path(path)
    tokens = read_text(path, error=ModelLoadError, kind="a bmdp-tool text file").split()
    try:
        n, k, nt = int(tokens[0]), int(tokens[1]), int(tokens[2])
        terminal = np.array(tokens[3:3 + nt], dtype=np.int64)
        rest = tokens[3 + nt:]
        if len(terminal) != nt or len(rest) % 5:
            raise ValueError("the transition lines must have 5 fields each")
        table = np.array(rest, dtype=object).reshape(-1, 5)
        src, act, dst = (np.array(table[:, i], dtype=np.int64) for i in range(3))
        lower, upper = (np.array(table[:, i], dtype=np.float64) for i in (3, 4))
    except (ValueError, IndexError) as exc:
        raise ModelLoadError(f"{path}: not a bmdp-tool file ({exc})") from None
    if np.any((terminal < 0) | (terminal >= n)):
        raise ModelLoadError(f"{path}: terminal state outside 0..{n - 1}")
    if len(act) and (act.min() < 0 or act.max() >= k):
        raise ModelLoadError(f"{path}: action index outside 0..{k - 1}")
    key = src * k + act
    if np.any(np.diff(key) < 0):
        raise ModelLoadError(f"{path}: lines are not sorted by source state and action")
    starts = np.flatnonzero(np.r_[True, np.diff(key) != 0]) if len(key) else np.zeros(0, dtype=np.int64)
    choice_state, choice_act = src[starts], act[starts]
    if len(starts) and (choice_state.min() < 0 or choice_state.max() >= n):
        raise ModelLoadError(f"{path}: source state outside 0..{n - 1}")
    counts = np.bincount(choice_state, minlength=n)
    choice_offsets = np.r_[0, np.cumsum(counts)]
    if np.any(choice_act != np.arange(len(starts)) - choice_offsets[choice_state]):
        raise ModelLoadError(f"{path}: the actions of a state must be numbered 0, 1, ... without gaps")
    mask = np.zeros(n, dtype=bool)
    mask[terminal] = True
    try:
        return IMDP(
            choice_offsets=choice_offsets,
            branch_offsets=np.r_[starts, len(src)],
            successors=dst,
            lower=lower,
            upper=upper,
            action_names=tuple(str(i) for i in range(k)),
            choice_actions=choice_act,
            labels={terminal_label: mask},
            initial=initial,
        )
    except InvalidModelError as exc:
        raise ModelLoadError(f"{path}: {exc}") from None
