"""Names an export format can hold: every action and label is written under a legal name, never refused.

What each format allows:

* PRISM language and PRISM explicit: actions and labels are PRISM identifiers (``[A-Za-z_][A-Za-z0-9_]*``)
  and no keyword; ``init`` and ``deadlock`` are built-in labels (PRISM refuses to define them in a model
  and, importing ``.lab`` files, ignores a ``deadlock`` of the file and computes its own);
* DRN: no whitespace or brackets; ``init`` marks the initial state;
* UMB: any name; ``init`` is the initial state;
* bmdp-tool: holds no names.

A name a format cannot hold gets a deterministic legal one: characters the format forbids become
``_``; a PRISM name starting with a digit (or empty) gets the prefix ``a`` (actions) or ``l``
(labels), so Storm's numeric actions ``0, 1, ...`` become ``a0, a1, ...``; a keyword or reserved name
gets a trailing ``_`` (``deadlock`` -> ``deadlock_``); a clash with a name already taken gets
``_2``, ``_3``, ... Legal names are kept, and renamed ones are assigned in model order, so the same
model always gets the same names. The built-in labels of a model read through Storm (``init`` on the
initial state, an empty ``deadlock``) are not user labels and are left to the formats' own means.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from ..imdp import IMDP

__all__ = ["Renaming", "legal_names", "PRISM_KEYWORDS", "FORMAT_NAMES"]

#: Words of the PRISM language that cannot name an action or a label.
PRISM_KEYWORDS = frozenset(
    """A bool clock const ctmc C double dtmc E endinit endinvariant endmodule endobservables endplayer
    endrewards endsystem false formula filter func F global G init invariant I int label lmdp max mdp
    min module X nondeterministic observable observables of Pmax Pmin P player pomdp popta probabilistic
    prob pta rate rewards Rmax Rmin R S smg stochastic system true U W""".split()
)

#: Names of the formats in messages.
FORMAT_NAMES = {"prism": "PRISM-language", "explicit": "PRISM explicit", "drn": "DRN", "umb": "UMB",
                "bmdp-tool": "bmdp-tool"}

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_DRN_FORBIDDEN = re.compile(r"[\s\[\]]")


@dataclass(frozen=True)
class Renaming:
    """The names an export changed: original -> written, for actions and for labels."""

    actions: Mapping[str, str] = field(default_factory=dict)
    labels: Mapping[str, str] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.actions or self.labels)

    def changes(self) -> list[str]:
        """One ``kind 'original' -> 'written'`` item per changed name, actions first."""
        return [f"{kind} {old!r} -> {new!r}" for kind, names in (("action", self.actions), ("label", self.labels))
                for old, new in names.items()]

    def comment_lines(self, fmt: str) -> list[str]:
        """The mapping as comment lines of the written file."""
        if not self:
            return []
        return [f"names the {FORMAT_NAMES[fmt]} format cannot hold, written as legal ones (original -> written):",
                *(f"  {item}" for item in self.changes())]

    def warning(self, fmt: str, where: str) -> str:
        """The one stderr line of an export that changed names; ``where`` says where the mapping is written."""
        return (f"warning: {FORMAT_NAMES[fmt]} export: renamed {', '.join(self.changes())} "
                f"(names the format cannot hold; the mapping is in {where})")


@dataclass(frozen=True)
class _Rules:
    action_ok: Callable[[str], bool]
    label_ok: Callable[[str], bool]
    fix: Callable[[str, str], str]  # (name, prefix) -> a legal name


def _prism_ok(name: str) -> bool:
    return bool(_IDENTIFIER.match(name)) and name not in PRISM_KEYWORDS


def _prism_fix(name: str, prefix: str) -> str:
    out = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not out or out[0].isdigit():
        out = prefix + out
    return out + "_" if out in PRISM_KEYWORDS or out in ("init", "deadlock") else out


def _drn_fix(name: str, prefix: str) -> str:
    out = _DRN_FORBIDDEN.sub("_", name) or prefix
    return out + "_" if out == "init" else out


_PRISM = _Rules(
    action_ok=lambda a: a == "" or _prism_ok(a),
    label_ok=lambda name: _prism_ok(name) and name not in ("init", "deadlock"),
    fix=_prism_fix,
)
_RULES = {
    "prism": _PRISM,
    "explicit": _PRISM,
    "drn": _Rules(
        action_ok=lambda a: not _DRN_FORBIDDEN.search(a),
        label_ok=lambda name: name != "" and name != "init" and not _DRN_FORBIDDEN.search(name),
        fix=_drn_fix,
    ),
    "umb": _Rules(action_ok=lambda a: True, label_ok=lambda name: name != "init",
                  fix=lambda name, prefix: name + "_"),
}


def legal_names(model: IMDP, fmt: str) -> tuple[tuple[str, ...], dict[str, np.ndarray], Renaming]:
    """The action names and the labels to write in format ``fmt``, and what was renamed.

    Returns ``(action_names, labels, renaming)``: ``action_names`` parallel to ``model.action_names``;
    ``labels`` the user labels (without the built-in ``init`` of the initial state and an empty
    ``deadlock``) under their written names, in model order.
    """
    if fmt not in _RULES:
        raise ValueError(f"format {fmt!r} holds no names; formats with names: {', '.join(_RULES)}")
    rules = _RULES[fmt]
    labels = {
        name: mask for name, mask in model.labels.items()
        if not (name == "init" and np.flatnonzero(mask).tolist() == [model.initial])
        and not (name == "deadlock" and not mask.any())
    }
    actions, renamed_actions = _assign(model.action_names, rules.action_ok, rules.fix, "a")
    written, renamed_labels = _assign(tuple(labels), rules.label_ok, rules.fix, "l")
    out = dict(zip(written, labels.values()))
    return actions, out, Renaming(actions=renamed_actions, labels=renamed_labels)


def _assign(names: tuple[str, ...], ok: Callable[[str], bool], fix: Callable[[str, str], str],
            prefix: str) -> tuple[tuple[str, ...], dict[str, str]]:
    taken = {name for name in names if ok(name)}
    out, renamed = [], {}
    for name in names:
        if ok(name):
            out.append(name)
            continue
        base = fix(name, prefix)
        new, k = base, 2
        while new in taken:
            new, k = f"{base}_{k}", k + 1
        taken.add(new)
        out.append(new)
        renamed[name] = new
    return tuple(out), renamed
