"""Pieces shared by the writers: the export error, float formatting, legal names and the header text."""

from __future__ import annotations

import logging

import numpy as np

from .. import __version__
from ..errors import BmdpError
from ..imdp import IMDP
from .names import legal_names

__all__ = [
    "ExportError",
    "float_strings",
    "export_names",
    "header_lines",
    "warn_zero_lower",
    "LOGGER",
]

#: Logger of the exporters; the one warning about zero lower bounds and the one about renamed names go here.
LOGGER = logging.getLogger("bmdp_mc.io")


class ExportError(BmdpError, ValueError):
    """A model cannot be written in the requested format (the message names the culprit), or bad export options."""


def float_strings(*arrays: np.ndarray) -> list[list[str]]:
    """Per array, shortest decimal strings that read back (correctly rounded) as exactly the same doubles.

    Each distinct value is formatted once (a product repeats its model's intervals per automaton state);
    ``-0.0`` is written as ``0.0``.
    """
    parts = [np.asarray(a, dtype=np.float64) + 0.0 for a in arrays]  # + 0.0 turns -0.0 into 0.0
    values, inverse = np.unique(np.concatenate(parts), return_inverse=True)
    strings = np.array(list(map(repr, values.tolist())), dtype=object)[inverse.reshape(-1)]
    cuts = np.cumsum([len(a) for a in parts])[:-1]
    return [chunk.tolist() for chunk in np.split(strings, cuts)]


def export_names(model: IMDP, fmt: str, where: str) -> tuple[tuple[str, ...], dict[str, np.ndarray], list[str]]:
    """Legal action names and labels for ``fmt`` (:func:`.names.legal_names`) and the header lines listing
    the renamed ones; a renaming is logged as one warning line saying that the mapping is in ``where``."""
    actions, labels, renaming = legal_names(model, fmt)
    if renaming:
        LOGGER.warning("%s", renaming.warning(fmt, where))
    return actions, labels, renaming.comment_lines(fmt)


def header_lines(model: IMDP, note: str | None, renamed: list[str] | tuple[str, ...] = ()) -> list[str]:
    """Comment text (without comment markers) opening every text export: the model's size, the ``epsilon``
    note and the renamed names."""
    lines = [
        f"interval MDP written by bmdp_mc {__version__}: {model.num_states} states, "
        f"{model.num_choices} choices, {model.num_transitions} transitions, initial state {model.initial}"
    ]
    if note:
        lines.append(note)
    return lines + list(renamed)


def warn_zero_lower(model: IMDP, fmt: str) -> None:
    """Log one warning line when the model has intervals ``[0, u]`` (Storm rejects ``[0, 0]`` too)."""
    zero = int(np.count_nonzero(model.lower == 0.0))
    if zero:
        LOGGER.warning(
            "warning: %d of %d transitions have lower bound 0; Storm and PRISM refuse unbounded "
            "reachability on such a model (%s export written as computed; epsilon=E raises them to E, "
            "which changes the values)",
            zero, model.num_transitions, fmt,
        )
