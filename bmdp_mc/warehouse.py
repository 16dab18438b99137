"""Warehouse maps of any size in the pattern of the bundled ``models/warehouse.json``.

A square ``size x size`` floor (metres) with the robot's start at (1, 1):

* **shelves**: 2 x 5 m obstacles in columns 5 m apart (aisles 3 m wide) starting 3 m from the left
  wall, leaving a corridor of at least 5 m along the right wall, and in rows 9 m apart (cross-aisles
  4 m wide), centred vertically;
* **pick regions** ``p1 .. pK`` (default K = 8): 1 x 1 m squares in the aisles against a shelf's long
  side, at a whole-metre offset along it, drawn without repetition from all such places by ``seed``;
* **processing station** ``p<K+1>``: a 2 x 2 m square in the right corridor, 1 m from the right wall,
  at a height drawn by ``seed``.

With the default 8 picks the names are those of the bundled map (``p1 .. p8`` picks, ``p9`` the
station), so the main job's tasks phiG and phiS apply unchanged. At size 20 the shelves are exactly
those of the bundled map. The target triangle count grows with the area like the bundled map's (826
at size 20). The draws use Python's :class:`random.Random`, so a (size, seed, picks) gives the same
file on every platform.
"""

from __future__ import annotations

import json
import random
from typing import Any

from .errors import UsageError

__all__ = ["warehouse", "format_workspace", "shelves", "MIN_SIZE", "MAX_SIZE", "TRIANGLES_PER_M2"]

#: Smallest side with one row of shelves (3 m margin, 5 m shelf, 3 m margin).
MIN_SIZE = 11
#: Largest side accepted (the JSON alone of a larger map is tens of megabytes).
MAX_SIZE = 1000
#: Target triangles per square metre: the bundled map's 826 triangles on 20 x 20 m.
TRIANGLES_PER_M2 = 826 / 400
SHELF = (2, 5)
COLUMN_PITCH, ROW_PITCH = 5, 9
LEFT, RIGHT, VERTICAL = 3, 5, 3


def shelves(size: int) -> list[list[int]]:
    """The shelves ``[x0, y0, x1, y1]`` of a ``size x size`` warehouse, column by column."""
    w, h = SHELF
    columns = (size - LEFT - RIGHT + (COLUMN_PITCH - w)) // COLUMN_PITCH
    rows = (size - 2 * VERTICAL + (ROW_PITCH - h)) // ROW_PITCH
    span = rows * ROW_PITCH - (ROW_PITCH - h)
    bottom = (size - span) // 2
    return [[LEFT + COLUMN_PITCH * i, bottom + ROW_PITCH * j, LEFT + COLUMN_PITCH * i + w, bottom + ROW_PITCH * j + h]
            for i in range(columns) for j in range(rows)]


def _pick_places(racks: list[list[int]]) -> list[list[int]]:
    """Every 1 x 1 square against a shelf's long side at a whole-metre offset, in a fixed order."""
    out = []
    for x0, y0, x1, y1 in racks:
        for offset in range(y1 - y0):
            y = y0 + offset
            out += [[x0 - 1, y, x0, y + 1], [x1, y, x1 + 1, y + 1]]
    return out


def warehouse(size: int, seed: int, *, picks: int = 8) -> dict[str, Any]:
    """The workspace (its JSON form, see :mod:`bmdp_mc.workspace`) of a ``size x size`` warehouse."""
    if not (isinstance(size, int) and MIN_SIZE <= size <= MAX_SIZE):
        raise UsageError(f"warehouse size must be a whole number of metres from {MIN_SIZE} to {MAX_SIZE}, got {size!r}")
    if not (isinstance(seed, int) and seed >= 0):
        raise UsageError(f"seed must be a whole number >= 0, got {seed!r}")
    racks = shelves(size)
    places = _pick_places(racks)
    if not (isinstance(picks, int) and 1 <= picks <= len(places)):
        raise UsageError(f"a {size} x {size} warehouse has room for 1 to {len(places)} pick regions, got {picks!r}")
    rng = random.Random(seed)
    chosen = [places[i] for i in rng.sample(range(len(places)), picks)]
    y = rng.randrange(1, size - 2)
    regions = {f"p{i + 1}": rect for i, rect in enumerate(chosen)}
    regions[f"p{picks + 1}"] = [size - 3, y, size - 1, y + 2]
    return {
        "name": f"warehouse_{size}_seed{seed}",
        "bounds": [0, 0, size, size],
        "obstacles": racks,
        "regions": regions,
        "start": [1, 1],
        "robot": {"sigma": 0.1, "umax": 1.0},
        "triangles": round(TRIANGLES_PER_M2 * size * size),
    }


def format_workspace(data: dict[str, Any]) -> str:
    """The workspace as JSON text with one obstacle and one region per line."""
    lines = ["{"]
    items = list(data.items())
    for k, (key, value) in enumerate(items):
        end = "," if k < len(items) - 1 else ""
        if key == "obstacles":
            body = ",\n".join(f"    {json.dumps(v)}" for v in value)
            lines.append(f'  "obstacles": [\n{body}\n  ]{end}')
        elif key == "regions":
            body = ",\n".join(f"    {json.dumps(n)}: {json.dumps(v)}" for n, v in value.items())
            lines.append(f'  "regions": {{\n{body}\n  }}{end}')
        else:
            lines.append(f"  {json.dumps(key)}: {json.dumps(value)}{end}")
    return "\n".join(lines + ["}"]) + "\n"
