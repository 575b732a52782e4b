"""TL, NE, SR, SPL, OSR by the benchmarks' own rules, pinned on the hand-made graph (nav_world.py)."""

from __future__ import annotations

import itertools

import pytest

from kg_schema.errors import BadInput
from services.agent.environments.mp3d_graph import Mp3dWorld, NavEpisode, score_trajectory
from tests.unit.agent.conftest import DATA_DIR
from tests.unit.agent.nav_world import SCAN, VP, write_world


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Mp3dWorld:
    return Mp3dWorld(write_world(tmp_path_factory.mktemp("nav")))


def score(world: Mp3dWorld, dataset: str, walked: str) -> dict:
    ep = NavEpisode(dataset, "1_0", SCAN, tuple(VP[k] for k in "sabc"), 0.0, "go",
                    obj_id="7" if dataset == "reverie" else None)
    return score_trajectory(world, ep, world.graph(SCAN), [VP[k] for k in walked])


def test_r2r_gold_path(world: Mp3dWorld) -> None:
    assert score(world, "r2r", "sabc") == {"instr_id": "1_0", "TL": 5.0, "NE": 0.0, "SR": 1.0, "SPL": 1.0,
                                           "OSR": 1.0, "moves": 3}


def test_r2r_success_is_strictly_within_3_m(world: Mp3dWorld) -> None:
    at_3 = score(world, "r2r", "sa")      # a is exactly 3.0 m from the goal along the graph
    assert (at_3["NE"], at_3["SR"], at_3["SPL"], at_3["OSR"]) == (3.0, 0.0, 0.0, 0.0)
    at_1_5 = score(world, "r2r", "sab")
    assert (at_1_5["NE"], at_1_5["SR"], at_1_5["SPL"]) == (1.5, 1.0, 1.0)  # TL 3.5 < shortest 5: SPL 1


def test_r2r_spl_and_tl_with_a_detour(world: Mp3dWorld) -> None:
    m = score(world, "r2r", "srsab")      # 2 + 2 + 2 + 1.5 m
    assert m["TL"] == pytest.approx(7.5)
    assert m["SR"] == 1.0
    assert m["SPL"] == pytest.approx(5.0 / 7.5)


def test_r2r_oracle_success_from_any_trajectory_viewpoint(world: Mp3dWorld) -> None:
    m = score(world, "r2r", "sabas")      # passed b (1.5 m), stopped at the start
    assert (m["SR"], m["OSR"], m["NE"]) == (0.0, 1.0, 5.0)
    assert score(world, "r2r", "s") == {"instr_id": "1_0", "TL": 0.0, "NE": 5.0, "SR": 0.0, "SPL": 0.0,
                                        "OSR": 0.0, "moves": 0}


def test_reverie_success_is_the_target_object_visible_at_the_end(world: Mp3dWorld) -> None:
    # b is 1.5 m from the goal (an R2R success) but object 7's visible_pos is empty there.
    at_b = score(world, "reverie", "sab")
    assert (at_b["SR"], at_b["OSR"], at_b["NE"]) == (0.0, 0.0, 1.5)
    at_c = score(world, "reverie", "sabc")
    assert (at_c["SR"], at_c["SPL"], at_c["OSR"]) == (1.0, 1.0, 1.0)
    passed = score(world, "reverie", "sabcb")  # saw it at c, stopped at b
    assert (passed["SR"], passed["OSR"], passed["SPL"]) == (0.0, 1.0, 0.0)
    detour = score(world, "reverie", "srsabc")
    assert detour["SPL"] == pytest.approx(5.0 / 9.0)


def test_reverie_without_target_is_bad_input(world: Mp3dWorld) -> None:
    ep = NavEpisode("reverie", "1_0", SCAN, (VP["s"], VP["c"]), 0.0, "go", obj_id=None)
    with pytest.raises(BadInput, match="objId"):
        score_trajectory(world, ep, world.graph(SCAN), [VP["s"]])


# --- cross-check on real episodes against the official scripts' logic, re-implemented independently ---

def _official_graph(scan: str):  # type: ignore[no-untyped-def]
    """load_nav_graphs of Matterport3DSimulator tasks/R2R/utils.py, written out independently."""
    import json

    import networkx as nx

    data = json.loads((DATA_DIR / "mp3d" / "connectivity" / f"{scan}_connectivity.json").read_text())
    g = nx.Graph()
    for item in data:
        if item["included"]:
            for j, conn in enumerate(item["unobstructed"]):
                if conn and data[j]["included"]:
                    p, q = item["pose"], data[j]["pose"]
                    g.add_edge(item["image_id"], data[j]["image_id"],
                               weight=((p[3] - q[3]) ** 2 + (p[7] - q[7]) ** 2 + (p[11] - q[11]) ** 2) ** 0.5)
    return g


def _official_visible(scan: str, vp: str, obj_id: str) -> bool:
    """eval_release.py's test: the objId is listed with a non-empty visible_pos in the viewpoint's BBox file."""
    import json

    file = DATA_DIR / "reverie" / "BBox" / f"{scan}_{vp}.json"
    objs = json.loads(file.read_text()).get(vp, {}) if file.exists() else {}
    return bool(objs.get(obj_id, {}).get("visible_pos"))


@pytest.mark.parametrize("dataset", ["r2r", "reverie"])
def test_scores_of_real_trajectories_equal_the_official_rules(dataset: str) -> None:

    import networkx as nx

    from evaluation.nav_baselines import run_random
    from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment
    from services.agent.nav_split import read_episodes

    world = Mp3dWorld(DATA_DIR)
    env = Mp3dGraphEnvironment(world)
    episodes, _ = read_episodes(DATA_DIR, dataset, "val_seen")
    successes = 0
    for ep in episodes[::37][:30]:
        ours = run_random(env, ep, seed=1)
        path = env.trajectory
        dist = dict(nx.all_pairs_dijkstra_path_length(_official_graph(ep.scan)))
        goal = ep.path[-1]
        length = sum(dist[a][b] for a, b in itertools.pairwise(path))
        shortest = dist[path[0]][goal]
        if dataset == "r2r":
            success = dist[path[-1]][goal] < 3.0
            oracle = min(dist[vp][goal] for vp in path) < 3.0
        else:
            seen = [_official_visible(ep.scan, vp, str(ep.obj_id)) for vp in path]
            success, oracle = seen[-1], any(seen)
        successes += success
        assert ours["TL"] == pytest.approx(length)
        assert ours["NE"] == pytest.approx(dist[path[-1]][goal])
        assert (ours["SR"], ours["OSR"]) == (float(success), float(oracle))
        assert ours["SPL"] == pytest.approx(shortest / max(length, shortest) if success else 0.0)
    assert successes < 30  # a random walk: the check saw failures (and, on R2R, usually a success too)
