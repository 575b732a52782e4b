"""The floor rule of the scans' drawings (services/webapp/scans.py, docs/web.md) on levels made to
show each of its steps, and a scan's view on the hand-made graph."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.agent.environments.mp3d_graph import Mp3dWorld, UnknownScan
from services.webapp.scans import scan_view, storey_of, storeys
from tests.unit.agent.nav_world import SCAN, VP, write_world


def test_one_floor_with_a_few_stairs_viewpoints_is_one_storey() -> None:
    levels = [0.0] * 40 + [0.05] * 10 + [0.4, 0.9]    # two stairs viewpoints above the floor
    assert storeys(levels) == [(0.0, 0.05)]
    assert storey_of(0.9, storeys(levels)) == 0


def test_two_floors_with_stairs_between_are_two_storeys_and_stairs_go_to_the_nearer() -> None:
    levels = [0.0] * 30 + [0.6, 1.2, 1.9] + [3.0] * 20
    ranges = storeys(levels)
    assert ranges == [(0.0, 0.0), (3.0, 3.0)]
    assert [storey_of(v, ranges) for v in (0.6, 1.2, 1.9)] == [0, 0, 1]


def test_a_sunken_room_joins_its_storey_and_a_small_band_is_not_a_floor() -> None:
    # 0.5 m below the main floor (a split level) and a band of 2 viewpoints (under 5% of them).
    levels = [-0.5] * 15 + [0.0] * 60 + [1.4, 1.4] + [2.9] * 25
    assert storeys(levels) == [(-0.5, 0.0), (2.9, 2.9)]


def test_cameras_of_other_heights_stand_on_the_same_floor(tmp_path: Path) -> None:
    data = write_world(tmp_path)
    view = scan_view(Mp3dWorld(data), SCAN)
    by_id = {v.id: v for v in view.viewpoints}
    # nav_world: every camera 1.5 m above its floor; u is 1.5 m up the stairs, the only one there.
    assert by_id[VP["s"]].level == pytest.approx(-1.5) and by_id[VP["u"]].level == pytest.approx(0.0)
    assert {v.floor for v in view.viewpoints} == {0} and len(view.floors) == 1
    assert VP["x"] not in by_id                      # excluded viewpoints are not drawn
    assert len(view.edges) == 6 and all(i < j for i, j in view.edges)
    with pytest.raises(UnknownScan):
        scan_view(Mp3dWorld(data), "noSuchScan")
