"""The files the page opens (services/webapp/files.py), on the hand-made graph: an episodes file as
`eval nav --episodes` writes it, a trajectories file joined with its split and scored again, a plans
file with each plan's first divergence, and every kind of unreadable file named by file and record."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from evaluation.plan_errors import episode_row
from services.agent.environments.mp3d_graph import Mp3dWorld
from services.webapp.files import BadFile, open_file
from services.webapp.workspace import Workspace
from tests.unit.agent.nav_world import VP, write_world


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return write_world(tmp_path / "data")


@pytest.fixture
def workspace(data: Path) -> Workspace:
    return Workspace(data)


@pytest.fixture
def written(data: Path, tmp_path: Path) -> tuple[str, str]:
    """(episodes file, trajectories file) of one real `eval nav` run on the hand-made split."""
    episodes, trajectories = tmp_path / "episodes.json", tmp_path / "trajectories.json"
    run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True, progress=False,
                                      baselines=False), trajectories=trajectories, episodes_file=episodes)
    return episodes.read_text(), trajectories.read_text()


def opened(workspace: Workspace, name: str, content: str, **kw: str):  # type: ignore[no-untyped-def]
    return open_file(name, content, workspace.world, workspace.split_episodes, **kw)


def test_an_episodes_file_opens_as_written(workspace: Workspace, written: tuple[str, str]) -> None:
    result = opened(workspace, "episodes.json", written[0])
    assert result.kind == "episodes" and result.dataset == "r2r" and len(result.episodes) == 2
    assert [e.model_dump(mode="json") for e in result.episodes] == json.loads(written[0])
    assert result.scans == ["testScan01"] and result.plans == []


def test_a_trajectories_file_gets_its_splits_gold_paths_and_the_same_scores(workspace: Workspace,
                                                                              written: tuple[str, str]) -> None:
    episodes = {e["instr_id"]: e for e in json.loads(written[0])}
    result = opened(workspace, "trajectories.json", written[1], dataset="r2r", split="val_seen")
    assert result.kind == "trajectories" and len(result.episodes) == 2
    for e in result.episodes:
        mine = episodes[e.instr_id]
        assert e.agent_path == mine["agent_path"] and e.gold_path == mine["gold_path"]
        assert e.metrics.model_dump() == pytest.approx(mine["metrics"])
        assert e.pieces == [] and len(e.moves) == len(e.agent_path) - 1


def test_turns_in_place_and_bare_viewpoints_are_read(workspace: Workspace) -> None:
    rows = [{"instr_id": "1_0", "trajectory": [VP["s"], [VP["s"], 1.5, 0.0], [VP["a"], 0.0, 0.0], VP["b"], VP["c"]]}]
    [episode] = opened(workspace, "t.json", json.dumps(rows), dataset="r2r", split="val_seen").episodes
    assert episode.agent_path == [VP[k] for k in "sabc"] and episode.metrics.sr == 1.0


@pytest.mark.parametrize(("content", "message"), [
    ("{not json", "t.json: not JSON: "),
    ("[]", "t.json: the list holds no records"),
    ('"a string"', "t.json: not a JSON list of records"),
    ('[{"hello": 1}]', "t.json: record 1: its first record is none of an episode"),
    ('[{"instr_id": "9_9", "trajectory": [["x", 0, 0]]}]', "t.json: record 1 (instr_id 9_9): instr_id 9_9 is not an "
                                                           "instruction of r2r val_seen"),
    (json.dumps([{"instr_id": "1_0", "trajectory": [[VP["s"], 0, 0]]},
                 {"instr_id": "1_1", "trajectory": [[VP["s"], 0, 0], ["nowhere", 0, 0]]}]),
     "t.json: record 2 (instr_id 1_1): trajectory.1: viewpoint nowhere is not in scan testScan01"),
    (json.dumps([{"instr_id": "1_0", "trajectory": [[VP["s"], 0, 0], [VP["c"], 0, 0]]}]),
     "record 1 (instr_id 1_0): trajectory.1: " + VP["c"] + " is not a neighbour of " + VP["s"]),
    (json.dumps([{"instr_id": "1_0", "trajectory": [[VP["a"], 0, 0]]}]), "trajectory.0: " + VP["a"] + " is not the "
                                                                         "instruction's start"),
    ('[{"instr_id": "1_0", "trajectory": "s"}]', "record 1 (instr_id 1_0): trajectory: "),
])
def test_an_unreadable_trajectories_file_names_the_file_and_the_record(workspace: Workspace, content: str,
                                                                       message: str) -> None:
    with pytest.raises(BadFile) as exc:
        opened(workspace, "t.json", content, dataset="r2r", split="val_seen")
    assert message in str(exc.value)


def test_a_trajectories_file_needs_its_dataset_and_split(workspace: Workspace, written: tuple[str, str]) -> None:
    with pytest.raises(BadFile, match="give both"):
        opened(workspace, "t.json", written[1])
    with pytest.raises(BadFile, match="cannot read its split: no r2r split 'val_unseen'"):
        opened(workspace, "t.json", written[1], dataset="r2r", split="val_unseen")


def test_a_broken_episode_record_is_named(workspace: Workspace, written: tuple[str, str]) -> None:
    records = json.loads(written[0])
    del records[1]["agent_path"]
    with pytest.raises(BadFile) as exc:
        opened(workspace, "episodes.json", json.dumps(records))
    assert str(exc.value) == "episodes.json: record 2 (instr_id 1_1): agent_path: Field required"


def plans_file(rows: list[dict]) -> str:
    return "".join(json.dumps(r) + "\n" for r in rows)


def test_a_plans_file_marks_each_plans_first_divergence(workspace: Workspace) -> None:
    gold = [("gotolocation", ("countertop",)), ("pickupobject", ("apple",)), ("gotolocation", ("fridge",))]
    frame = {"obj": "apple", "recep": "fridge"}
    rows = [episode_row("a/ann0", "put an apple in the fridge", "pick_and_place_simple", "FloorPlan1", gold, gold,
                        frame, frame),
            episode_row("b/ann0", "put an apple in the fridge", "pick_and_place_simple", "FloorPlan2", gold,
                        [gold[0], ("pickupobject", ("tomato",)), gold[2]], frame, frame)]
    result = opened(workspace, "plans.jsonl", plans_file(rows))
    assert result.kind == "plans" and result.episodes == []
    exact, wrong = result.plans
    assert exact.exact and exact.divergence is None
    assert (wrong.exact, wrong.divergence, wrong.divergence_kind) == (False, 1, "object")
    with pytest.raises(BadFile, match=r"plans.jsonl: record 2 \(line 3\): not JSON: "):
        opened(workspace, "plans.jsonl", plans_file(rows[:1]) + "\n{oops\n")
    with pytest.raises(BadFile, match=r"plans.jsonl: record 1 \(uid a/ann0\): gold: "):
        opened(workspace, "plans.jsonl", plans_file([{**rows[0], "gold": "nope"}]))


def test_the_world_is_read_once(workspace: Workspace, data: Path) -> None:
    assert isinstance(workspace.world, Mp3dWorld)
    first = workspace.split_episodes("r2r", "val_seen")
    assert workspace.split_episodes("r2r", "valid_seen") is first     # either spelling of the split
    assert set(first) == {"1_0", "1_1"}
