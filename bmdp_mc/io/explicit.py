"""PRISM's explicit format: ``.tra`` (transitions), ``.lab`` (labels) and ``.sta`` (states), as imported
by ``prism -importmodel model.tra,lab,sta`` (PRISM 4.9 reads interval models this way; Storm does not
read this format).

Files, for a path stem ``model`` (the writer and reader take either ``model`` or ``model.tra``):

* ``model.tra``: first line ``states choices transitions``, then one line ``src choice dst [lo,hi] action``
  per transition, sorted by source, local choice index and target. Every probability is an interval
  without spaces, a point one as ``[p,p]`` (PRISM detects an interval model from the first lines, so a
  plain ``1`` would make it expect numbers). An empty action name is left out.
* ``model.lab``: ``0="init" 1="name" ...`` then ``state: i j`` for every state with a label.
* ``model.sta``: ``(s)`` then ``i:(i)``; state valuations of the model are not written.

PRISM allows no comment line in any of the three files (its ``.tra`` reader takes the first line as the
header, its ``.lab`` and ``.sta`` readers take the first line as the label or variable list). The header
note of an ``epsilon`` export and the list of renamed names (actions and labels are PRISM identifiers,
see :mod:`.names`; PRISM ignores a ``deadlock`` label of a ``.lab`` file, so a non-empty one is written as
``deadlock_``) therefore go to a fourth file, ``model.tra.note``, which PRISM ignores.
Numbers are shortest round-trip decimals; Java's parser reads them back exactly.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..atomic import write_files
from ..errors import InvalidModelError, ModelLoadError
from ..imdp import IMDP
from ..textfile import read_text
from ._common import export_names, float_strings, header_lines

__all__ = ["write_explicit", "read_explicit", "explicit_paths"]

_LABEL = re.compile(r'(\d+)="([^"]+)"')
_SPLIT = str.maketrans("[,]", "   ")


def explicit_paths(path: str | os.PathLike) -> tuple[Path, Path, Path]:
    """The ``.tra``, ``.lab`` and ``.sta`` paths of a stem or of a ``.tra`` path."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix == ".tra" else path
    return tuple(stem.parent / (stem.name + ext) for ext in (".tra", ".lab", ".sta"))  # type: ignore[return-value]


def write_explicit(model: IMDP, path: str | os.PathLike, *, note: str | None = None) -> list[Path]:
    """Write ``model`` as ``.tra``/``.lab``/``.sta`` (plus ``.tra.note`` with ``note`` and renamed names, if
    any); returns the paths. Each file is written atomically, and all of them before the first is renamed
    into place."""
    tra, lab, sta = explicit_paths(path)
    extra = tra.parent / (tra.name + ".note")
    action_names, labels, renamed = export_names(model, "explicit", str(extra))
    n, m, t = model.num_states, model.num_choices, model.num_transitions
    local = np.arange(m) - np.repeat(model.choice_offsets[:-1], np.diff(model.choice_offsets))
    bc = model.branch_choice
    src = model.choice_state[bc].tolist()
    choice = local[bc].tolist()
    names = [(" " + a) if a else "" for a in action_names]
    act = [names[a] for a in model.choice_actions[bc].tolist()]
    lo, hi = float_strings(model.lower, model.upper)
    lines = [f"{n} {m} {t}"]
    lines += [
        f"{s} {c} {d} [{a},{b}]{x}"
        for s, c, d, a, b, x in zip(src, choice, model.successors.tolist(), lo, hi, act)
    ]
    files = {tra: "\n".join(lines) + "\n"}

    names = ["init", *labels]
    masks = np.zeros((len(names), n), dtype=bool)
    masks[0, model.initial] = True
    for i, mask in enumerate(labels.values(), start=1):
        masks[i] = mask
    out = [" ".join(f'{i}="{name}"' for i, name in enumerate(names))]
    for s in np.flatnonzero(masks.any(axis=0)).tolist():
        out.append(f"{s}: " + " ".join(map(str, np.flatnonzero(masks[:, s]).tolist())))
    files[lab] = "\n".join(out) + "\n"
    files[sta] = "(s)\n" + "".join(f"{i}:({i})\n" for i in range(n))
    if note or renamed:
        files[extra] = "\n".join(header_lines(model, note, renamed)) + "\n"
    return write_files(files)


def read_explicit(path: str | os.PathLike) -> IMDP:
    """Read ``.tra`` and ``.lab`` files as written by :func:`write_explicit` (or by PRISM for an interval MDP).

    ``path`` is the stem or the ``.tra`` path; the ``.lab`` file is optional (without it state 0 is
    initial and there are no labels). An unnamed choice is named ``c<i>``, ``i`` being its position among
    the choices of its state (as when Storm reads an unlabelled choice).
    """
    tra, lab, _ = explicit_paths(path)
    text = read_text(tra, error=ModelLoadError, kind="a PRISM explicit .tra text file")
    head, _, body = text.partition("\n")
    try:
        n, m, t = (int(x) for x in head.split())
    except ValueError:
        raise ModelLoadError(f"{tra}: line 1 must be 'states choices transitions', got {head!r}") from None
    rows = _rows(body, t, tra)
    try:
        src, choice, dst = (np.array(col, dtype=np.int64) for col in rows[:3])
        lower, upper = (np.array(col, dtype=np.float64) for col in rows[3:5])
    except ValueError as exc:
        raise ModelLoadError(f"{tra}: malformed number ({exc})") from None
    action = rows[5]
    if t and (min(src.min(), choice.min(), dst.min()) < 0 or choice.max() >= m):
        raise ModelLoadError(f"{tra}: negative index, or choice index >= the {m} choices of the header")
    key = src * m + choice
    if np.any(np.diff(key) < 0):
        raise ModelLoadError(f"{tra}: lines are not sorted by source state and choice")
    first = np.r_[True, np.diff(key) != 0]
    starts = np.flatnonzero(first)
    if len(starts) != m:
        raise ModelLoadError(f"{tra}: header says {m} choices, the lines have {len(starts)}")
    choice_state = src[starts]
    local = choice[starts]
    counts = np.bincount(choice_state, minlength=n)
    if len(counts) != n:
        raise ModelLoadError(f"{tra}: state {int(choice_state.max())} outside 0..{n - 1}")
    choice_offsets = np.r_[0, np.cumsum(counts)]
    if np.any(local != np.arange(m) - choice_offsets[choice_state]):
        raise ModelLoadError(f"{tra}: the choices of a state must be numbered 0, 1, ... without gaps")
    names = [action[i] or f"c{j}" for i, j in zip(starts.tolist(), local.tolist())]
    action_names, choice_actions = np.unique(np.array(names, dtype=str), return_inverse=True)
    labels, initial = _read_labels(lab, n) if lab.exists() else ({}, 0)
    try:
        return IMDP(
            choice_offsets=choice_offsets,
            branch_offsets=np.r_[starts, t],
            successors=dst,
            lower=lower,
            upper=upper,
            action_names=tuple(action_names.tolist()),
            choice_actions=choice_actions,
            labels=labels,
            initial=initial,
        )
    except InvalidModelError as exc:
        raise ModelLoadError(f"{tra}: {exc}") from None


def _rows(body: str, t: int, tra: Path) -> list:
    """Columns src, choice, dst, lo, hi (string arrays) and action (list of str) of the transition lines."""
    lines = body.rstrip("\n").split("\n") if body.strip() else []
    if len(lines) != t:
        raise ModelLoadError(f"{tra}: header says {t} transitions, the file has {len(lines)} lines")
    flat = body.translate(_SPLIT).split()
    width = len(flat) // t if t else 5
    if width in (5, 6) and len(flat) == width * t and body.count(" ") == (width - 2) * t:
        table = np.array(flat, dtype=object).reshape(t, width)  # every line has the same shape
        return [table[:, i] for i in range(5)] + [table[:, 5].tolist() if width == 6 else [""] * t]
    rows = []
    for no, line in enumerate(lines, start=2):
        fields = line.translate(_SPLIT).split()
        if len(fields) not in (5, 6) or not re.search(r" \[[^ ]+,[^ ]+\]( |$)", line):
            raise ModelLoadError(f"{tra}: line {no}: expected 'src choice dst [lo,hi] action', got {line!r}")
        rows.append(fields if len(fields) == 6 else fields + [""])
    cols = list(zip(*rows)) if rows else [()] * 6
    return [np.array(c, dtype=object) for c in cols[:5]] + [list(cols[5])]


def _read_labels(lab: Path, n: int) -> tuple[dict[str, np.ndarray], int]:
    lines = read_text(lab, error=ModelLoadError, kind="a PRISM explicit .lab text file").splitlines()
    names = {int(i): name for i, name in _LABEL.findall(lines[0] if lines else "")}
    masks = {name: np.zeros(n, dtype=bool) for name in names.values()}
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        state, _, rest = line.partition(":")
        try:
            s = int(state)
            for i in rest.split():
                masks[names[int(i)]][s] = True
        except (ValueError, KeyError, IndexError):
            raise ModelLoadError(f"{lab}: line {no}: expected 'state: label indices', got {line!r}") from None
    init = masks.pop("init", None)
    masks.pop("deadlock", None)
    initial = np.flatnonzero(init) if init is not None else np.array([0])
    if len(initial) != 1:
        raise ModelLoadError(f"{lab}: {len(initial)} initial states; exactly one is needed")
    return masks, int(initial[0])
