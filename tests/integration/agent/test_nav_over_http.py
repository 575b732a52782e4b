"""EventNav end to end: real Neo4j, the real kg_api and planner over HTTP, the agent's HttpPlanner,
the Matterport3D graph environment, on real R2R and REVERIE val_seen episodes."""

from __future__ import annotations

import pytest

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from kg_schema.instructions import RuleExtractor
from services.agent.action_model import ActionChoice, ScriptedActionModel
from services.agent.backtracking import BacktrackingController
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld
from services.agent.environments.mp3d_navigation import NAV_MAX_SUBTASKS, Mp3dNavigation
from services.agent.episode import run_episode
from services.agent.http_planner import HttpPlanner
from services.agent.nav_split import read_episodes
from services.agent.settings import AgentSettings
from tests.conftest import DATA_DIR

pytestmark = pytest.mark.integration

KEYS = {"episodes", "sr", "spl", "ne", "tl", "osr", "backtracks", "replans"}


def settings() -> AgentSettings:
    return AgentSettings(_env_file=None)  # type: ignore[call-arg]


@pytest.mark.parametrize(("dataset", "mode"), [("r2r", "planS"), ("reverie", "planF"), ("r2r", "planD")])
def test_eval_nav_runs_real_episodes_through_the_planner_service(nav_kg_url: str, nav_planner_url: str,
                                                                  dataset: str, mode: str) -> None:
    out = run_nav_evaluation(NavEvalOptions(
        data_dir=DATA_DIR, dataset=dataset, split="val_seen", mode=mode, backtrack=True, limit=4,
        kg_url=nav_kg_url, planner_url=nav_planner_url, progress=False), settings())
    assert out["episodes"] == 4 and out["errors"] == 0
    assert set(out) >= KEYS and all(set(b) >= KEYS for b in out["baselines"].values())
    assert out["baselines"]["shortest"]["sr"] == 1.0
    assert out["d_avg_source"].startswith("kg_api")  # W from the graph's own statistics
    # Every episode asked the planner at least for its first subtask and for the next after it.
    assert out["planner_calls"] >= 2 * out["episodes"] + out["replans"]
    assert out["replans"] == out["backtracks"]


def test_the_planner_decomposes_the_instruction_and_replans_with_the_graph(nav_planner_url: str) -> None:
    episodes, _ = read_episodes(DATA_DIR, "r2r", "val_seen")
    ep = next(e for e in episodes if 3 <= len(RuleExtractor().split(e.instruction)) <= 8)
    pieces = RuleExtractor().split(ep.instruction)
    env = Mp3dGraphEnvironment(Mp3dWorld(DATA_DIR))
    assert env.reset(ep).candidates
    # First subtask: one move with R under the threshold (backtrack); then done after one move each.
    model = ScriptedActionModel([ActionChoice(0, 0, 0.1)] + [ActionChoice(0, 1, 0.9)] * 12)
    replanned: list[tuple[str, list[str]]] = []
    with HttpPlanner(nav_planner_url, "r2r", "planS", "kg") as planner:
        replan = planner.replan

        def recording_replan(*args, **kwargs):  # type: ignore[no-untyped-def]
            step = replan(*args, **kwargs)
            replanned.append((step.text, [c["text"] for c in planner.last_candidates]))
            return step

        planner.replan = recording_replan  # type: ignore[method-assign]
        result = run_episode(planner, Mp3dNavigation(env, model), ep, BacktrackingController(3),
                             max_subtasks=NAV_MAX_SUBTASKS)
    subtasks = [a.subtask for a in result.attempts]
    assert subtasks[0] == pieces[0]
    assert result.attempts[0].outcome == "backtracked" and result.attempts[0].walked_back == 1
    assert result.backtracks == result.replans == 1
    assert result.trajectory[0] == result.trajectory[2] == ep.path[0]  # walked back to the start
    # The replacement is never the failed piece: a retrieved successor (L, from kg_api) sharing its
    # words, or the failed piece merged with the next one.
    (text, candidates), = replanned
    assert result.attempts[1].replan and text == subtasks[1] != pieces[0]
    assert candidates, "planS re-planning retrieved nothing from the knowledge service"
    assert text in candidates or text == ", ".join(pieces[:2])
    # Then the plan goes on with the instruction's own pieces (after those a merge covered), to the end.
    rest = pieces[2:] if text == ", ".join(pieces[:2]) else pieces[1:]
    assert subtasks[2:] == rest and result.stopped_by.value == "planner_done"
    assert result.metrics["TL"] > 0
