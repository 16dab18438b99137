"""Storm's explicit DRN format with interval values, as read by
``stormpy.build_model_from_drn[stormpy.Interval](path, options)`` (``build_choice_labeling`` keeps actions).

Layout::

    // interval MDP written by bmdp_mc ...
    @type: MDP
    @value_type: double-interval
    @parameters

    @reward_models

    @nr_states
    3
    @nr_choices
    4
    @model
    state 0 init goal
    <TAB>action a
    <TAB><TAB>1 : [0.4, 1.0]

States in order, choices in the model's order, targets ascending; the initial state carries ``init``.
Label and action names contain no whitespace or brackets (others are written under legal names, see
:mod:`.names`, listed in the header comment); an empty action name is written as Storm's ``__NOLABEL__``;
a ``deadlock`` label is an ordinary label, as in Storm's own DRN files. A label of no state does not
appear: DRN names labels only on state lines. Numbers are shortest round-trip decimals, which Storm's
DRN parser reads back exactly. Rewards and state valuations are not written.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..atomic import write_file
from ..imdp import IMDP
from ._common import export_names, float_strings, header_lines

__all__ = ["write_drn"]


def write_drn(model: IMDP, path: str | os.PathLike, *, note: str | None = None) -> list[Path]:
    """Write ``model`` as a DRN file at ``path``; ``note`` goes into the header comment."""
    path = Path(path)
    action_names, labels, renamed = export_names(model, "drn", f"the header comment of {path}")
    n, m, t = model.num_states, model.num_choices, model.num_transitions
    co, bo = model.choice_offsets, model.branch_offsets
    suffix = [""] * n
    suffix[model.initial] = " init"
    for name, mask in labels.items():
        for s in np.flatnonzero(mask).tolist():
            suffix[s] += " " + name
    lo, hi = float_strings(model.lower, model.upper)
    names = [f"\taction {a or '__NOLABEL__'}" for a in action_names]

    # every state line, choice line and branch line at its position in the file (vectorised layout)
    cs = model.choice_state
    state_pos = np.arange(n) + co[:-1] + bo[co[:-1]]
    choice_pos = cs + 1 + np.arange(m) + bo[:-1]
    bc = model.branch_choice
    branch_pos = cs[bc] + 1 + bc + 1 + np.arange(t)
    lines = np.empty(n + m + t, dtype=object)
    lines[state_pos] = [f"state {s}{x}" for s, x in enumerate(suffix)]
    lines[choice_pos] = [names[a] for a in model.choice_actions.tolist()]
    lines[branch_pos] = [f"\t\t{d} : [{a}, {b}]" for d, a, b in zip(model.successors.tolist(), lo, hi)]

    head = [f"// {line}" for line in header_lines(model, note, renamed)]
    head += ["@type: MDP", "@value_type: double-interval", "@parameters", "", "@reward_models", "",
             "@nr_states", str(n), "@nr_choices", str(m), "@model"]
    return [write_file(path, "\n".join(head + lines.tolist()) + "\n")]
