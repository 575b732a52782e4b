"""`eval nav --instruction coarse`: R2R's instruction cut down to its goal by the documented rule,
the agent given only that, REVERIE refused (its instructions are goals already)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from kg_schema.errors import BadInput
from kg_schema.instructions import coarse_goal
from tests.unit.agent.nav_world import write_world


@pytest.mark.parametrize(("instruction", "goal"), [
    ("Turn around and go straight. Take a left at the wall and go straight.",
     "Take a left at the wall and go straight."),
    ("Walk down one flight of stairs and stop on the landing.",
     "Walk down one flight of stairs and stop on the landing."),
    ("Turn right and go into the room. Wait there.", "Turn right and go into the room. Wait there."),  # < 4 words
    ("Go up the stairs.  Turn left.\n Stop in front of the   brown couch!", "Stop in front of the brown couch!"),
    ("", ""),
])
def test_the_goal_is_the_last_sentence_or_two(instruction: str, goal: str) -> None:
    assert coarse_goal(instruction) == goal


def test_eval_nav_gives_the_agent_only_the_goal(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import evaluation.nav as nav

    data = write_world(tmp_path)
    split = data / "r2r" / "R2R_val_seen.json"
    items = json.loads(split.read_text())
    for item in items:  # a route sentence before each goal
        item["instructions"] = [f"Turn around and walk into the hall. {t}" for t in item["instructions"]]
    split.write_text(json.dumps(items))
    told: list[str] = []
    real = nav.run_episode

    def spy(planner, env, episode, controller, **kw):  # type: ignore[no-untyped-def]
        told.append(episode.instruction)
        return real(planner, env, episode, controller, **kw)

    monkeypatch.setattr(nav, "run_episode", spy)
    full = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", progress=False,
                                             baselines=False))
    full_texts, told[:] = list(told), []
    coarse = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", instruction="coarse",
                                               progress=False, baselines=False))
    assert (full["instruction"], coarse["instruction"]) == ("full", "coarse")
    assert told == [coarse_goal(t) for t in full_texts]
    pairs = zip(told, full_texts, strict=True)
    assert all(c.startswith("Turn around") and not t.startswith("Turn around") for t, c in pairs)
    with pytest.raises(BadInput, match="coarse goals already"):
        NavEvalOptions(data_dir=data, dataset="reverie", split="val_seen", instruction="coarse")
