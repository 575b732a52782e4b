"""`eval plan-diff`: plans compared piece by piece on episodes run on the hand-made graph, the SR
where they differ, and the files it refuses."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from cli.main import main
from evaluation.nav_episodes_file import episode_record, write_episodes
from evaluation.plan_diff import compare_plans
from services.agent.action_model import ActionChoice, ScriptedActionModel
from services.agent.backtracking import BacktrackingController
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from tests.unit.agent.nav_world import write_world
from tests.unit.agent.test_agent_nav_loop import ListPlanner, episode, hop, run_nav_episode


def run_to_file(data: Path, out: Path, replans: list[str], ids: tuple[str, ...] = ("e1", "e2")) -> Path:
    """Each episode backtracks once (R < x on its second move), is re-planned with `replans`, then
    ends in place with S = 1 and stops."""
    records = []
    for instr_id in ids:
        env = Mp3dGraphEnvironment(Mp3dWorld(data))
        ep = replace(episode(), instr_id=instr_id)
        env.reset(ep)
        script = [ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "u"), 0, 0.1),
                  ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(None, 1, 0.7),
                  ActionChoice(None, 0, 0.9, stop=True)]
        result = run_nav_episode(ep, env, ScriptedActionModel(script), ListPlanner(["go", "on"], replans=list(replans)),
                                 BacktrackingController(3))
        records.append(episode_record(ep, result))
    write_episodes(out, records)
    return out


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return write_world(tmp_path / "data")


def test_plans_that_differ_at_the_replan_are_counted_there(data: Path, tmp_path: Path) -> None:
    a = run_to_file(data, tmp_path / "a.json", ["go"])
    b = run_to_file(data, tmp_path / "b.json", ["go along the hall"])
    r = compare_plans(a, b)
    assert (r["episodes"], r["plans_differ"], r["first_difference_at_replan"]) == (2, 2, 2)
    assert r["first_difference_at_next"] == 0 and r["differ_samples"] == ["e1", "e2"]
    assert r["sr_a"] == r["sr_b"] == r["sr_a_where_differ"] == r["sr_b_where_differ"]
    assert r["success_only_a"] == r["success_only_b"] == 0
    assert compare_plans(a, a)["plans_differ"] == 0


def test_whitespace_alone_is_not_a_different_plan(data: Path, tmp_path: Path) -> None:
    a = run_to_file(data, tmp_path / "a.json", ["go  on"])
    b = run_to_file(data, tmp_path / "b.json", ["go on"])
    assert compare_plans(a, b)["plans_differ"] == 0


def test_files_of_other_episodes_or_not_episode_files_are_refused(data: Path, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    a = run_to_file(data, tmp_path / "a.json", ["go"])
    other = run_to_file(data, tmp_path / "other.json", ["go"], ids=("e1", "e3"))
    assert main(["eval", "plan-diff", str(a), str(other)]) == 2
    assert "hold different episodes" in capsys.readouterr().err
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps([{"instr_id": "e1"}]))
    assert main(["eval", "plan-diff", str(a), str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and "not an `eval nav --episodes` file" in err
    empty = tmp_path / "empty.json"
    empty.write_text("[]")
    assert main(["eval", "plan-diff", str(empty), str(a)]) == 2
    assert "holds no episodes" in capsys.readouterr().err
