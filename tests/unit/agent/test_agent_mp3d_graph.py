"""The Matterport3D graph environment: the reader (hand-made and real scans), observations, moves."""

from __future__ import annotations

import json
import math
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

import pytest

from kg_schema.errors import BadInput
from services.agent.environments.mp3d_graph import (
    Mp3dGraphEnvironment,
    Mp3dWorld,
    NavEpisode,
    UnknownScan,
    heading_step,
    read_scan_graph,
    wrap_angle,
)
from services.agent.nav_split import read_episodes
from tests.unit.agent.conftest import DATA_DIR
from tests.unit.agent.nav_world import SCAN, VP, write_world


@pytest.fixture
def world(tmp_path: Path) -> Mp3dWorld:
    return Mp3dWorld(write_world(tmp_path))


def episode(dataset: str = "r2r", path: str = "sabc", heading: float = 0.0) -> NavEpisode:
    return NavEpisode(dataset=dataset, instr_id="1_0", scan=SCAN, path=tuple(VP[k] for k in path),
                      heading=heading, instruction="go", obj_id="7" if dataset == "reverie" else None, file="f.json")


def test_hand_made_graph_edges_positions_and_directions(world: Mp3dWorld) -> None:
    g = world.graph(SCAN)
    assert VP["x"] not in g  # excluded viewpoints are not nodes, and no edge leads to them
    assert g.neighbours(VP["c"]) == [VP["b"]]
    assert sorted(g.neighbours(VP["s"])) == sorted([VP["a"], VP["l"], VP["r"]])
    assert g.edge_length(VP["a"], VP["u"]) == pytest.approx(math.hypot(1, 1.5))
    assert g.heading(VP["s"], VP["a"]) == pytest.approx(0.0)            # +y
    assert g.heading(VP["s"], VP["r"]) == pytest.approx(math.pi / 2)    # +x: clockwise
    assert g.heading(VP["s"], VP["l"]) == pytest.approx(-math.pi / 2)
    assert g.elevation(VP["a"], VP["u"]) == pytest.approx(math.atan2(1.5, 1.0))
    assert g.distance(VP["s"], VP["c"]) == pytest.approx(5.0)
    assert g.distance(VP["a"], VP["c"]) == 3.0
    assert g.shortest_path(VP["l"], VP["c"]) == [VP[k] for k in "lsabc"]


def test_angles() -> None:
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert heading_step(math.radians(89)) == 3
    assert heading_step(math.radians(-90)) == 9
    assert heading_step(math.radians(350)) == 0


def test_unknown_scan_and_missing_viewpoint_are_bad_input(world: Mp3dWorld) -> None:
    with pytest.raises(UnknownScan, match="nope"):
        world.graph("nope")
    env = Mp3dGraphEnvironment(world)
    bad = NavEpisode("r2r", "9_0", SCAN, (VP["s"], "f" * 32), 0.0, "go", file="R2R_x.json")
    with pytest.raises(BadInput, match=r"R2R_x.json: 9_0: .*ffff"):
        env.reset(bad)


def test_observation_directions_objects_and_visited(world: Mp3dWorld) -> None:
    env = Mp3dGraphEnvironment(world)
    obs = env.reset(episode())
    by_heading = {round(math.degrees(c.heading)): c for c in obs.candidates}
    assert set(by_heading) == {0, 90, -90}
    assert by_heading[90].objects == ("sofa",)              # view 15: heading step 3 = east
    assert by_heading[-90].objects == ("kitchen cabinet",)  # '#' joins words in the files
    assert by_heading[0].objects == ()
    assert obs.around == ("kitchen cabinet", "sofa")
    assert obs.moves == 0 and obs.moves_left == 15 and obs.back is None   # nowhere to go back to at the start
    obs = env.move(by_heading[90].index)                    # to r; now facing east
    back = obs.candidates[0]
    assert back.visited and math.degrees(abs(back.heading)) == pytest.approx(180)
    assert obs.back == back.index                           # the way back to s
    assert obs.around == () and back.objects == ()        # r has no BBox file: nothing annotated
    assert "objects around: none annotated" in obs.text() and "visited: nothing annotated" in obs.text()


def test_budget_walk_back_and_stop(world: Mp3dWorld) -> None:
    env = Mp3dGraphEnvironment(world, max_moves=4)
    obs = env.reset(episode())
    ahead = next(c.index for c in obs.candidates if abs(c.heading) < 0.1)
    env.move(ahead)                                           # s -> a
    obs = env.observation()
    env.move(next(c.index for c in obs.candidates if abs(c.heading) < 0.1))  # a -> b
    assert env.walk_back(0) == 2                              # b -> a -> s, both count
    assert env.trajectory == [VP[k] for k in "sabas"]
    assert env.moves_left == 0 and env.done
    with pytest.raises(RuntimeError):
        env.move(0)


def _strings(value: Any) -> list[str]:
    """Every string inside an observation (dataclass fields, tuples), recursively."""
    if isinstance(value, str):
        return [value]
    if is_dataclass(value):
        return [s for f in fields(value) for s in _strings(getattr(value, f.name))] + [value.text()]
    if isinstance(value, tuple | list):
        return [s for v in value for s in _strings(v)]
    return []


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_observations_of_real_episodes_leak_no_ids_goal_or_path(dataset: str) -> None:
    world = Mp3dWorld(DATA_DIR)
    env = Mp3dGraphEnvironment(world)
    episodes, errors = read_episodes(DATA_DIR, dataset, "val_seen")
    assert not errors
    checked = 0
    for ep in episodes[::97][:8]:
        graph = world.graph(ep.scan)
        ids = set(graph.positions)
        bbox_ids: set[str] = set()
        for path in (DATA_DIR / "reverie" / "BBox").glob(f"{ep.scan}_*.json"):
            for objs in json.loads(path.read_text()).values():
                bbox_ids |= set(objs)
        obs = env.reset(ep)
        for _ in range(3):  # the start and two moves along the gold path's first edges
            strings = _strings(obs)
            text = obs.text()
            assert not any(vp in s for vp in ids for s in strings), "a viewpoint id leaked"
            assert not set(strings) & bbox_ids, "an object id leaked"
            assert not any(vp in text for vp in ep.path)
            assert all(isinstance(c.index, int) and 0 <= c.index < len(obs.candidates) for c in obs.candidates)
            if not obs.candidates:
                break
            obs = env.move(0)
        checked += 1
    assert checked == 8


def test_real_scans_read_as_the_connectivity_files_say() -> None:
    conn = DATA_DIR / "mp3d" / "connectivity"
    files = sorted(conn.glob("*_connectivity.json"))
    assert len(files) >= 60
    total = 0
    for file in files[::15]:
        scan = file.name.split("_")[0]
        entries = json.loads(file.read_text())
        g = read_scan_graph(file, scan)
        included = [e for e in entries if e["included"]]
        assert len(g.positions) == len(included)
        total += len(included)
        e = included[0]
        assert g.positions[e["image_id"]] == (e["pose"][3], e["pose"][7], e["pose"][11])
        ids = [x["image_id"] for x in entries]
        expected = {ids[j] for j, free in enumerate(e["unobstructed"]) if free and entries[j]["included"]}
        assert set(g.neighbours(e["image_id"])) == expected
    assert total > 500


def test_real_r2r_gold_paths_are_walkable_and_their_distance_matches() -> None:
    world = Mp3dWorld(DATA_DIR)
    episodes, _ = read_episodes(DATA_DIR, "r2r", "val_seen")
    for ep in episodes[::3][:60]:
        g = world.graph(ep.scan)
        walked = sum(g.edge_length(a, b) for a, b in zip(ep.path, ep.path[1:], strict=False))
        assert all(b in g.neighbours(a) for a, b in zip(ep.path, ep.path[1:], strict=False))
        # R2R paths are shortest paths: the graph's distance equals the walked length.
        assert g.distance(ep.path[0], ep.path[-1]) == pytest.approx(walked, abs=1e-6)
