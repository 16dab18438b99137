"""The PRISM language: an ``mdp`` with one module, one variable ``s`` (the state index) and interval updates.

Layout::

    // interval MDP written by bmdp_mc ...
    mdp

    module imdp
      s : [0..n-1] init s0;
      [action] s=i -> [l,u]:(s'=j) + [l,u]:(s'=k);
      ...
    endmodule

    label "goal" = s=3 | (s>=7 & s<=9);

One command per choice, in the model's order (so Storm's local choice indices match ours); every
probability is an interval, degenerate ones as ``[p,p]``. Action and label names are PRISM identifiers
(others are written under legal names, see :mod:`.names`, listed in the header comment); an empty action
name is written as ``[]``. Rewards and state valuations are not written.

For interchange of small models: Storm's PRISM builder is roughly quadratic in such flat files (about
40 s at 8k states); use DRN or UMB for big ones. Numbers are written as Python's shortest round-trip
decimals, which PRISM (Java's correctly rounded parser) reads back exactly; Storm's PRISM parser is not
correctly rounded and may read a decimal up to 2 ulps off (its DRN and UMB readers are exact).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import write_file
from ..imdp import IMDP
from ._common import export_names, float_strings, header_lines

__all__ = ["write_prism", "state_set_expression"]


def write_prism(model: IMDP, path: str | os.PathLike, *, note: str | None = None) -> list[Path]:
    """Write ``model`` as a PRISM-language file at ``path``; ``note`` goes into the header comment."""
    path = Path(path)
    action_names, labels, renamed = export_names(model, "prism", f"the header comment of {path}")
    lo, hi = float_strings(model.lower, model.upper)
    branches = [f"[{a},{b}]:(s'={t})" for a, b, t in zip(lo, hi, model.successors.tolist())]
    bo = model.branch_offsets.tolist()
    actions = [action_names[a] for a in model.choice_actions.tolist()]
    states = model.choice_state.tolist()
    commands = [
        f"  [{actions[c]}] s={states[c]} -> {' + '.join(branches[bo[c]:bo[c + 1]])};"
        for c in range(model.num_choices)
    ]
    out = [f"// {line}" for line in header_lines(model, note, renamed)]
    out += ["mdp", "", "module imdp", f"  s : [0..{model.num_states - 1}] init {model.initial};"]
    out += commands
    out += ["endmodule", ""]
    out += [f'label "{name}" = {state_set_expression(mask)};' for name, mask in labels.items()]
    return [write_file(path, "\n".join(out) + "\n")]


def state_set_expression(mask: np.ndarray, var: str = "s") -> str:
    """A PRISM expression over ``var`` true exactly on the states of ``mask``, with runs as ranges."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return "false"
    if len(idx) == len(mask):
        return "true"
    cut = np.flatnonzero(np.diff(idx) != 1) + 1
    starts = idx[np.r_[0, cut]].tolist()
    ends = idx[np.r_[cut - 1, len(idx) - 1]].tolist()
    return " | ".join(
        f"{var}={a}" if a == b else f"({var}>={a} & {var}<={b})" for a, b in zip(starts, ends)
    )
