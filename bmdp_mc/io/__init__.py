"""Exports of interval MDPs to the formats of other tools, and readers of the two Storm cannot read.

* :func:`export` -- one entry point, ``format`` one of :data:`FORMATS`;
* :mod:`.prism` (PRISM language), :mod:`.explicit` (PRISM ``.tra/.lab/.sta``), :mod:`.drn` (Storm DRN),
  :mod:`.umb` (unified Markov binary), :mod:`.bmdp_tool` (bmdp-tool / IntervalMDP.jl);
* :func:`read_explicit`, :func:`read_bmdp_tool` -- readers of our explicit and bmdp-tool files (PRISM
  language, DRN and UMB files are read through Storm: :mod:`.stormpy_models`);
* :func:`legal_names` -- the names a format can hold (:mod:`.names`): an export never refuses a name, it
  writes a deterministic legal one, logs one warning line and lists the mapping in the output.

Fidelity: bounds are written as computed, as decimals that read back as the same doubles (UMB: the
doubles themselves). Only ``epsilon`` changes a bound (see :mod:`._epsilon`), and every export then says
so: in a header comment (PRISM language, DRN), the UMB index, or a ``.note`` file beside formats that
allow no comments (PRISM explicit, bmdp-tool). Every file is written atomically (:mod:`bmdp_mc.atomic`).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..imdp import IMDP
from ._common import ExportError, warn_zero_lower
from ._epsilon import raise_zero_lower
from .bmdp_tool import read_bmdp_tool, write_bmdp_tool
from .drn import write_drn
from .explicit import explicit_paths, read_explicit, write_explicit
from .names import Renaming, legal_names
from .prism import write_prism
from .umb import write_umb

__all__ = ["export", "output_files", "FORMATS", "ExportError", "Renaming", "legal_names", "read_explicit",
           "read_bmdp_tool"]

_WRITERS = {
    "prism": write_prism,
    "explicit": write_explicit,
    "drn": write_drn,
    "umb": write_umb,
    "bmdp-tool": write_bmdp_tool,
}

#: Export format names, as accepted by :func:`export` and ``bmdp-mc export --format``.
FORMATS: tuple[str, ...] = tuple(_WRITERS)

#: Formats whose main consumers (Storm, PRISM) refuse unbounded reachability with zero lower bounds.
NEEDS_POSITIVE_LOWER = frozenset({"prism", "explicit", "drn", "umb"})


def export(
    model: IMDP,
    path: str | os.PathLike,
    format: str,
    epsilon: float | None = None,
    *,
    terminal_label: str | None = None,
    pad_actions: bool = False,
) -> list[Path]:
    """Write ``model`` to ``path`` in ``format``; returns the files written.

    Parameters
    ----------
    model : the interval MDP (an abstraction's, or a product's ``.imdp``).
    path : output file; for ``explicit`` the ``.tra`` path or its stem (``.lab``/``.sta`` go beside it).
    format : one of :data:`FORMATS`.
    epsilon : if given, first raise every lower bound ``0 < upper`` to ``epsilon`` and drop the ``[0, 0]``
        transitions (this changes the model's values), and say so in the output. Without it, a model
        with zero lower bounds exported to a Storm/PRISM format logs one warning line (logger
        ``bmdp_mc.io``; with no logging configured, Python prints it on stderr).
    terminal_label : bmdp-tool only: label of the terminal states (default ``accept``, else ``goal``).
    pad_actions : bmdp-tool only: give every state the same number of actions (for IntervalMDP.jl).
    """
    if format not in _WRITERS:
        raise ExportError(f"unknown export format {format!r}; choose one of: {', '.join(FORMATS)}")
    if format != "bmdp-tool" and (terminal_label is not None or pad_actions):
        raise ExportError("terminal_label and pad_actions apply to the bmdp-tool format only")
    note = None
    if epsilon is not None:
        model, note = raise_zero_lower(model, epsilon)
    elif format in NEEDS_POSITIVE_LOWER:
        warn_zero_lower(model, format)
    options = {"terminal_label": terminal_label, "pad_actions": pad_actions} if format == "bmdp-tool" else {}
    return _WRITERS[format](model, path, note=note, **options)


def output_files(path: str | os.PathLike, format: str) -> list[Path]:
    """Every file an export to ``path`` in ``format`` may write (note files included)."""
    if format == "explicit":
        tra, lab, sta = explicit_paths(path)
        return [tra, lab, sta, tra.parent / (tra.name + ".note")]
    path = Path(path)
    return [path, path.parent / (path.name + ".note")] if format == "bmdp-tool" else [path]
