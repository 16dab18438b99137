"""``bmdp-mc workspace warehouse``: maps in the bundled warehouse's pattern, valid at every size,
reproducible from (size, seed), and the bundled 100 x 100 instance is what the command writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shapely.geometry import box

from bmdp_mc.cli import main
from bmdp_mc.errors import UsageError
from bmdp_mc.ltl import parse
from bmdp_mc.experiment import SPECS
from bmdp_mc.warehouse import MIN_SIZE, shelves, warehouse
from bmdp_mc.workspace import load_workspace, parse_workspace

ROOT = Path(__file__).resolve().parents[1]


def test_size_20_has_the_bundled_shelves_names_and_triangle_count():
    bundled = json.loads((ROOT / "models" / "warehouse.json").read_text())
    made = warehouse(20, 0)
    assert sorted(made["obstacles"]) == sorted(bundled["obstacles"])
    assert list(made["regions"]) == list(bundled["regions"]) == [f"p{i}" for i in range(1, 10)]
    assert made["triangles"] == bundled["triangles"] == 826
    assert (made["start"], made["robot"], made["bounds"]) == (bundled["start"], bundled["robot"], bundled["bounds"])


@pytest.mark.parametrize("size,seed", [(MIN_SIZE, 0), (23, 5), (37, 2), (50, 1), (64, 9)])
def test_every_map_is_valid_with_picks_against_shelves_and_the_station_in_the_right_corridor(size, seed):
    data = warehouse(size, seed)
    ws = parse_workspace(data)
    racks = [box(*r) for r in data["obstacles"]]
    assert racks and all(0 < r.bounds[0] and r.bounds[2] <= size - 5 for r in racks)
    *picks, station = data["regions"].values()
    assert len(picks) == 8 and len({tuple(p) for p in picks}) == 8
    for p in picks:
        square = box(*p)
        assert square.area == 1 and any(square.touches(r) and square.intersection(r).length == 1 for r in racks)
    assert box(*station).area == 4 and station[0] == size - 3 and station[2] == size - 1
    assert ws.free.contains(box(*station)) and ws.in_free([[1, 1]]).all()
    for spec in SPECS.values():
        assert set(parse(spec).propositions) <= set(ws.region_names)


def test_the_seed_places_the_regions_and_the_shelves_depend_on_the_size_only():
    assert warehouse(50, 3) == warehouse(50, 3)
    assert warehouse(50, 3)["regions"] != warehouse(50, 4)["regions"]
    assert warehouse(50, 3)["obstacles"] == warehouse(50, 4)["obstacles"] == shelves(50)
    assert list(warehouse(30, 0, picks=3)["regions"]) == ["p1", "p2", "p3", "p4"]


def test_the_bundled_100_map_is_what_the_command_writes(tmp_path, capsys):
    out = tmp_path / "w.json"
    assert main(["workspace", "warehouse", "--size", "100", "--seed", "1", "-o", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"{out}: warehouse_100_seed1, 100 x 100 m, 190 shelves")
    assert out.read_bytes() == (ROOT / "models" / "warehouse_100.json").read_bytes()
    ws = load_workspace(out)
    assert ws.triangles == 20650 and len(ws.obstacles) == 190


def test_bad_sizes_and_pick_counts_are_refused():
    with pytest.raises(UsageError, match="from 11 to 1000, got 10"):
        warehouse(10, 0)
    with pytest.raises(UsageError, match="room for 1 to 10 pick regions, got 11"):
        warehouse(11, 0, picks=11)
