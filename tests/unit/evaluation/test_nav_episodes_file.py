"""`eval nav --episodes`: each record built from the loop's result on the hand-made graph (moves,
pieces, S and R, backtracks, a rewind), the file against its committed JSON Schema, and the option."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from cli.main import main
from evaluation.nav import NavEvalOptions, run_nav_evaluation
from evaluation.nav_episodes_file import SCHEMA_FILE, MoveKind, episode_record, json_schema
from kg_schema.errors import BadInput
from kg_schema.paths import PROJECT_ROOT
from services.agent.action_model import ActionChoice, ScriptedActionModel
from services.agent.backtracking import BacktrackingController
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from services.agent.environments.mp3d_navigation import Rewind
from tests.unit.agent.nav_world import VP, write_world
from tests.unit.agent.test_agent_nav_loop import ListPlanner, episode, hop, run_nav_episode


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return write_world(tmp_path / "data")


def schema() -> dict:
    return json.loads((PROJECT_ROOT / SCHEMA_FILE).read_text(encoding="utf-8"))


def test_the_committed_schema_is_the_records_schema() -> None:
    assert schema() == json.loads(json_schema()), \
        f"{SCHEMA_FILE} is stale: run `python -m evaluation.nav_episodes_file > {SCHEMA_FILE}`"


def test_a_backtrack_a_done_in_place_and_a_done_move_are_recorded_move_by_move(data: Path) -> None:
    env = Mp3dGraphEnvironment(Mp3dWorld(data))
    env.reset(episode())
    script = [ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "u"), 0, 0.1),  # R < x
              ActionChoice(hop(env, "s", "l"), 0, 0.6), ActionChoice(None, 1, 0.7),              # S = 1 in place
              ActionChoice(hop(env, "l", "s"), 1, 0.9),                                          # S = 1 moving
              ActionChoice(None, 0, 0.9, stop=True)]
    model = ScriptedActionModel(script)
    result = run_nav_episode(episode(), env, model, ListPlanner(["go", "on", "last"], replans=["go"]),
                             BacktrackingController(3))
    record = episode_record(episode(), result)
    assert record.agent_path == [VP[k] for k in "sauasls"] and record.gold_path == [VP[k] for k in "sabc"]
    assert [(m.move, m.kind, m.piece, m.s, m.r) for m in record.moves] == [
        (1, MoveKind.OWN, 0, 0, 0.8), (2, MoveKind.OWN, 0, 0, 0.1), (3, MoveKind.WALK_BACK, 0, None, None),
        (4, MoveKind.WALK_BACK, 0, None, None), (5, MoveKind.OWN, 1, 0, 0.6), (6, MoveKind.OWN, 2, 1, 0.9)]
    assert [(p.subtask, p.outcome, p.replan, p.first_move, p.last_move, p.walked_back, p.done_in_place)
            for p in record.pieces] == [
        ("go", "backtracked", False, 1, 2, 2, False), ("go", "done", True, 5, 5, 0, True),
        ("on", "done", False, 6, 6, 0, False), ("last", "stopped", False, None, None, 0, False)]
    [bt] = record.backtracks
    assert (bt.piece, bt.at_move, bt.reason, bt.walk_back, bt.returned_to) == (0, 2, "r_below_threshold", (3, 4),
                                                                                VP["s"])
    assert record.stopped_by == "stop" and record.metrics.tl == pytest.approx(result.metrics["TL"])
    # The implied S and the readings are what the model reported with each move it made.
    made = [c for c in script if c.move is not None]
    assert [(m.s, m.r) for m in record.moves if m.kind is MoveKind.OWN] == [(c.s, c.r) for c in made]


def test_the_rewinds_moves_close_the_path(data: Path) -> None:
    env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=3, walk_back_in_budget=False)
    env.reset(episode())
    script = [ActionChoice(hop(env, "s", "a"), 0, 0.8, stop_p=0.1),
              ActionChoice(hop(env, "a", "b"), 0, 0.8, stop_p=0.7),
              ActionChoice(hop(env, "b", "c"), 0, 0.8, stop_p=0.3), ActionChoice(0, 0, 0.8, stop_p=0.2)]
    result = run_nav_episode(episode(), env, ScriptedActionModel(script), ListPlanner(["go"]),
                             BacktrackingController(5), rewind=Rewind.BEST_STOP)
    record = episode_record(episode(), result)
    assert record.rewound == 2 and record.stopped_by == "budget"
    assert [(m.kind, m.piece) for m in record.moves[-2:]] == [(MoveKind.REWIND, None)] * 2
    assert record.pieces[0].outcome == "cut" and record.pieces[0].last_move == 3


def test_a_result_whose_pieces_do_not_add_up_is_refused(data: Path) -> None:
    env = Mp3dGraphEnvironment(Mp3dWorld(data))
    env.reset(episode())
    result = run_nav_episode(episode(), env, ScriptedActionModel([ActionChoice(hop(env, "s", "a"), 1, 0.9)]),
                             ListPlanner(["go"]), BacktrackingController(3))
    result.trajectory.append(VP["b"])
    with pytest.raises(ValueError, match="account for 1 moves, the trajectory has 2"):
        episode_record(episode(), result)


def test_eval_nav_episodes_writes_one_valid_record_per_episode(data: Path, tmp_path: Path) -> None:
    out = tmp_path / "episodes.json"
    result = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                               progress=False, baselines=False), episodes_file=out)
    records = json.loads(out.read_text())
    jsonschema.validate(records, schema())
    assert len(records) == result["episodes"] == 2
    assert [r["metrics"]["sr"] for r in records] == [1.0 if r["agent_path"][-1] == VP["c"] else 0.0 for r in records]
    with pytest.raises(BadInput, match="its folder does not exist"):
        run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", progress=False),
                           episodes_file=tmp_path / "no" / "episodes.json")


def test_the_cli_takes_episodes(data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli-episodes.json"
    assert main(["eval", "nav", "--data", str(data), "--dataset", "reverie", "--split", "val_seen", "--quiet",
                 "--set", "baselines=false", "--episodes", str(out)]) == 0
    [record] = json.loads(out.read_text())
    assert record["dataset"] == "reverie" and record["obj_id"] == "7" and record["pieces"]
