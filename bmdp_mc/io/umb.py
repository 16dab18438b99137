"""UMB, the unified Markov binary format (https://github.com/pmc-tools/umb), as read by
``stormpy.build_model_from_umb``: an uncompressed tar archive of ``index.json`` and little-endian arrays.

Files written (the same names and types as Storm's own ``export_to_umb`` uses for an interval MDP):

* ``state-to-choices.bin``, ``choice-to-branches.bin``: uint64 CSR offsets;
* ``branch-to-target.bin``: uint64; ``branch-to-probability.bin``: float64 ``(lo, hi)`` pairs
  (``double-interval``, 128 bits per branch);
* ``state-is-initial.bin``: bit vector (uint64 words, least significant bit first);
* ``actions/choices/values.bin`` (uint32 action per choice), ``string-mapping.bin`` (uint64 CSR into)
  ``strings.bin`` (the UTF-8 action names);
* ``annotations/aps/<id>/states/values.bin``: one bit vector per label. UMB identifiers allow only
  ``[0-9a-z_-]``, so ``<id>`` is the label name lowercased with other characters replaced by ``_``
  (made unique with a numeric suffix); the ``alias`` in ``index.json`` is the exact name, which
  Storm uses as the label name.

The ``epsilon`` note and the list of renamed names (only a label ``init`` of other states than the
initial one: UMB holds any name) go into ``model-data.comment`` of ``index.json``. Rewards and state
valuations are not written. Everything is assembled with numpy in memory and written in one go.
"""

from __future__ import annotations

import io
import json
import os
import re
import tarfile
import time
from pathlib import Path

import numpy as np

from .. import __version__
from ..atomic import atomic_output
from ..imdp import IMDP
from ._common import export_names, header_lines

__all__ = ["write_umb", "ap_identifiers"]


def write_umb(model: IMDP, path: str | os.PathLike, *, note: str | None = None) -> list[Path]:
    """Write ``model`` as a UMB archive at ``path``; ``note`` goes into the index's model comment."""
    path = Path(path)
    action_names, labels, renamed = export_names(model, "umb", f"model-data.comment of {path}'s index.json")
    n, m, t = model.num_states, model.num_choices, model.num_transitions
    probabilities = np.empty((t, 2), dtype="<f8")
    probabilities[:, 0] = model.lower
    probabilities[:, 1] = model.upper
    encoded = [a.encode("utf-8") for a in action_names]
    files: dict[str, bytes] = {
        "state-to-choices.bin": model.choice_offsets.astype("<u8").tobytes(),
        "state-is-initial.bin": _bits(np.arange(n) == model.initial),
        "choice-to-branches.bin": model.branch_offsets.astype("<u8").tobytes(),
        "branch-to-target.bin": model.successors.astype("<u8").tobytes(),
        "branch-to-probability.bin": probabilities.tobytes(),
        "actions/choices/values.bin": model.choice_actions.astype("<u4").tobytes(),
        "actions/choices/string-mapping.bin": np.r_[0, np.cumsum([len(e) for e in encoded])].astype("<u8").tobytes(),
        "actions/choices/strings.bin": b"".join(encoded),
    }
    aps = {}
    for ident, (name, mask) in zip(ap_identifiers(labels), labels.items()):
        files[f"annotations/aps/{ident}/states/values.bin"] = _bits(mask)
        aps[ident] = {"alias": name, "applies-to": ["states"], "type": {"type": "bool", "size": 1}}
    index = {
        "format-version": 1,
        "format-revision": 0,
        "model-data": {"comment": " | ".join(header_lines(model, note, renamed))},
        "file-data": {"tool": "bmdp_mc", "tool-version": __version__, "creation-date": int(time.time())},
        "transition-system": {
            "time": "discrete",
            "#players": 1,
            "#states": n,
            "#initial-states": 1,
            "#choices": m,
            "#choice-actions": len(model.action_names),
            "#branches": t,
            "#branch-actions": 0,
            "#observations": 0,
            "branch-probability-type": {"type": "double-interval", "size": 128},
        },
    }
    if aps:
        index["annotations"] = {"aps": aps}
    with atomic_output(path) as out, tarfile.open(fileobj=out, mode="w", format=tarfile.USTAR_FORMAT) as tar:
        _add(tar, "index.json", json.dumps(index, indent=2).encode("utf-8"))
        for name, data in files.items():
            _add(tar, name, data)
    return [path]


def ap_identifiers(names) -> list[str]:
    """Distinct UMB identifiers (``[0-9a-z_-]+``) for label names, in order."""
    out: list[str] = []
    for name in names:
        base = re.sub(r"[^0-9a-z_-]", "_", name.lower()) or "_"
        ident, k = base, 1
        while ident in out:
            ident, k = f"{base}_{k}", k + 1
        out.append(ident)
    return out


def _bits(mask: np.ndarray) -> bytes:
    """A bool vector as UMB bit vector: LSB-first bits in little-endian uint64 words."""
    words = -(-len(mask) // 64)
    packed = np.packbits(np.asarray(mask, dtype=bool), bitorder="little")
    out = np.zeros(words * 8, dtype=np.uint8)
    out[: len(packed)] = packed
    return out.tobytes()


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    info.mode = 0o644
    tar.addfile(info, io.BytesIO(data))
