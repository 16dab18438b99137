"""Files bundled with the package: the reference warehouse map (``models/warehouse.json`` in the
repository, shipped in the wheel as package data of ``bmdp_mc.models``)."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["bundled_path", "BUNDLED"]

#: The bundled files (names inside ``models/``).
BUNDLED: tuple[str, ...] = ("warehouse.json",)


def bundled_path(name: str) -> Path:
    """The path of bundled file ``name`` (one of :data:`BUNDLED`): the installed package data, or the
    repository's ``models/`` when the package runs from a source tree that was not installed."""
    if name not in BUNDLED:
        raise ValueError(f"no bundled file {name!r}; bundled: {', '.join(BUNDLED)}")
    try:
        path = Path(str(importlib.resources.files("bmdp_mc.models").joinpath(name)))
    except ModuleNotFoundError:
        path = Path(__file__).resolve().parents[1] / "models" / name
    return path
