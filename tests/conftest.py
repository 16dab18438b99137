"""Fixtures shared by the abstraction tests: a small workspace file and its abstraction."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bmdp_mc.abstraction import Abstraction, build

#: A 4 x 3 map with one obstacle and one region, 60 triangles.
SMALL = {
    "name": "small",
    "bounds": [0, 0, 4, 3],
    "obstacles": [[1.5, 1, 2.5, 2]],
    "regions": {"goal": [3.2, 2.2, 3.8, 2.8]},
    "start": [0.5, 0.5],
    "robot": {"sigma": 0.1, "umax": 1.0},
    "triangles": 60,
}


@pytest.fixture(scope="module")
def small_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ws") / "small.json"
    path.write_text(json.dumps(SMALL))
    return path


@pytest.fixture(scope="module")
def small(small_file) -> Abstraction:
    return build(small_file, density=300, jobs=1)
