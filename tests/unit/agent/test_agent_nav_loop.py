"""The navigation loop with a scripted action model, the heuristic model, the baselines, the HTTP
planner client's requests, and `eval nav` on bad records; all on the hand-made graph (nav_world.py)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from evaluation.nav import (
    BACKTRACK_RULES,
    BacktrackRule,
    NavEvalOptions,
    format_table,
    run_nav_evaluation,
)
from evaluation.nav_baselines import forward_candidate, run_random, run_shortest, run_stop
from kg_schema.errors import BadInput
from services.agent.action_model import ActionChoice, ScriptedActionModel
from services.agent.backtracking import BacktrackingController
from services.agent.environments.mp3d_graph import Mp3dGraphEnvironment, Mp3dWorld, NavEpisode, NavObservation
from services.agent.environments.mp3d_navigation import NAV_MAX_SUBTASKS, Mp3dNavigation, Retry, Rewind
from services.agent.episode import EpisodeResult, run_episode
from services.agent.episode import StopReason as NavStop
from services.agent.heuristic_model import HeuristicActionModel, landmark_match, read_subtask
from services.agent.http_planner import HttpPlanner, WholeInstructionPlanner
from services.agent.nav_split import read_episodes
from services.agent.plan import PlanStep
from services.agent.settings import AgentSettings
from services.planner.client import PlannerClient
from tests.unit.agent.nav_world import R2R_INSTRUCTION, SCAN, VP, write_world


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return write_world(tmp_path)


@pytest.fixture
def env(data: Path) -> Mp3dGraphEnvironment:
    return Mp3dGraphEnvironment(Mp3dWorld(data))


def episode(instruction: str = R2R_INSTRUCTION, dataset: str = "r2r") -> NavEpisode:
    return NavEpisode(dataset, "1_0", SCAN, tuple(VP[k] for k in "sabc"), 0.0, instruction,
                      obj_id="7" if dataset == "reverie" else None)


def index_towards(obs: NavObservation, degrees: float) -> int:
    return min(obs.candidates, key=lambda c: abs(math.degrees(c.heading) - degrees)).index


class ListPlanner:
    """Plans the given subtasks in order; a re-plan answers the next of `replans`."""

    def __init__(self, subtasks: list[str], replans: list[str] | None = None) -> None:
        self.subtasks, self.replans = subtasks, list(replans or [])
        self.calls: list[tuple[str, int, str | None]] = []

    def next(self, task, caption, history, last_subtask):  # type: ignore[no-untyped-def]
        self.calls.append(("next", len(history), None))
        i = len(history)
        return PlanStep(self.subtasks[i]) if i < len(self.subtasks) else PlanStep("", done=True)

    def replan(self, task, caption, history, last_subtask, failed_subtask, reason):  # type: ignore[no-untyped-def]
        self.calls.append(("replan", len(history), reason))
        return PlanStep(self.replans.pop(0)) if self.replans else PlanStep("", done=True)


def run_nav_episode(ep: NavEpisode, env: Mp3dGraphEnvironment, model: Any, planner: Any,
                    controller: BacktrackingController, *, max_steps_per_subtask: int | None = None,
                    retry: Retry = Retry.START, restore_heading: bool = False, least_sure_below: float | None = None,
                    max_backtracks: int | None = None, rewind: Rewind = Rewind.OFF) -> EpisodeResult:
    """One episode on the graph through the engine, as `eval nav` runs it."""
    navigation = Mp3dNavigation(env, model, retry=retry, restore_heading=restore_heading,
                                least_sure_below=least_sure_below, rewind=rewind, step_cap=max_steps_per_subtask)
    return run_episode(planner, navigation, ep, controller, max_subtasks=NAV_MAX_SUBTASKS,
                       max_backtracks=max_backtracks)


# --- the loop ---

def test_done_plans_the_next_subtask_and_planner_done_ends(env: Mp3dGraphEnvironment) -> None:
    obs = env.reset(episode())
    ahead = index_towards(obs, 0)
    # After s -> a the straight-ahead neighbour is again index_towards 0; compute from the graph.
    script = [ActionChoice(ahead, 1, 0.9)]
    planner = ListPlanner(["walk ahead"])
    result = run_nav_episode(episode(), env, ScriptedActionModel(script), planner, BacktrackingController(3))
    assert [a.outcome for a in result.attempts] == ["done"]
    assert result.stopped_by is NavStop.PLANNER_DONE
    assert result.trajectory == [VP["s"], VP["a"]]
    assert planner.calls == [("next", 0, None), ("next", 1, None)]
    assert result.metrics["TL"] == 2.0


def test_backtrack_walks_back_counts_in_tl_replans_and_avoids_the_failed_first_move(
        env: Mp3dGraphEnvironment) -> None:
    obs = env.reset(episode())
    right, ahead = index_towards(obs, 90), index_towards(obs, 0)
    model = ScriptedActionModel([ActionChoice(right, 0, 0.1),   # R < 0.25: backtrack
                                 ActionChoice(ahead, 1, 0.9),   # re-planned subtask: done
                                 ActionChoice(None, 1, 1.0, stop=True)])
    planner = ListPlanner(["turn right", "stop"], replans=["walk ahead"])
    result = run_nav_episode(episode(), env, model, planner, BacktrackingController(3))
    assert [(a.outcome, a.walked_back, a.replan) for a in result.attempts] == [
        ("backtracked", 1, False), ("done", 0, True), ("stopped", 0, False)]
    assert (result.backtracks, result.replans) == (1, 1)
    assert result.attempts[0].reason == "r_below_threshold"
    assert result.trajectory == [VP[k] for k in "srsa"]
    assert result.metrics["TL"] == pytest.approx(6.0)            # 2 out, 2 back, 2 ahead
    assert model.calls[1] == ("walk ahead", 0, frozenset({right}))
    assert planner.calls[1] == ("replan", 0, "r_below_threshold")


def test_max_backtracks_turns_r_off_for_the_rest_of_the_episode(env: Mp3dGraphEnvironment) -> None:
    obs = env.reset(episode())
    right, ahead = index_towards(obs, 90), index_towards(obs, 0)
    script = [ActionChoice(right, 0, 0.1),    # R < 0.25: backtrack (the first)
              ActionChoice(ahead, 0, 0.1),    # R < 0.25 again: with K = 1 not judged any more
              ActionChoice(None, 1, 1.0, stop=True)]
    one = run_nav_episode(episode(), env, ScriptedActionModel(list(script)), ListPlanner(["go"], replans=["go"]),
                          BacktrackingController(3), max_backtracks=1)
    assert [a.outcome for a in one.attempts] == ["backtracked", "stopped"] and one.backtracks == 1
    assert one.trajectory == [VP[k] for k in "srsa"]
    free = run_nav_episode(episode(), env, ScriptedActionModel(list(script)),
                           ListPlanner(["go"], replans=["go", "go"]), BacktrackingController(3))
    assert [a.outcome for a in free.attempts][:2] == ["backtracked", "backtracked"]
    none = run_nav_episode(episode(), env, ScriptedActionModel([script[0], script[2]]), ListPlanner(["go"]),
                           BacktrackingController(3), max_backtracks=0)
    assert none.backtracks == 0 and none.trajectory == [VP[k] for k in "sr"]
    with pytest.raises(ValueError):
        run_nav_episode(episode(), env, ScriptedActionModel(list(script)), ListPlanner(["go"]),
                        BacktrackingController(3), max_backtracks=-1)


def test_without_backtracking_a_low_r_runs_on(env: Mp3dGraphEnvironment) -> None:
    obs = env.reset(episode())
    model = ScriptedActionModel([ActionChoice(index_towards(obs, 90), 0, 0.1), ActionChoice(None, 1, 0.1)])
    result = run_nav_episode(episode(), env, model, ListPlanner(["go"]), BacktrackingController(3, backtracking=False))
    assert [a.outcome for a in result.attempts] == ["done"] and result.backtracks == 0


def test_the_move_budget_ends_the_episode(data: Path) -> None:
    env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=2)
    obs = env.reset(episode())
    right = index_towards(obs, 90)
    model = ScriptedActionModel([ActionChoice(right, 0, 0.8), ActionChoice(0, 0, 0.8), ActionChoice(0, 0, 0.8)])
    result = run_nav_episode(episode(), env, model, ListPlanner(["wander"]), BacktrackingController(5))
    assert result.stopped_by is NavStop.BUDGET
    assert result.metrics["moves"] == 2


def hop(env: Mp3dGraphEnvironment, here: str, there: str) -> int:
    """The candidate index of viewpoint `there` seen from `here` (candidates follow the graph's neighbours)."""
    return env.world.graph(SCAN).neighbours(VP[here]).index(VP[there])


def test_a_free_walk_back_counts_in_tl_but_not_in_the_budget(data: Path) -> None:
    # 3 moves: out to r (R below x: backtrack), back to s, then ahead s -> a -> b.
    def run(walk_back_in_budget: bool) -> tuple[list[str], float, NavStop]:
        env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=3, walk_back_in_budget=walk_back_in_budget)
        model = ScriptedActionModel([ActionChoice(hop(env, "s", "r"), 0, 0.1), ActionChoice(hop(env, "s", "a"), 0, 0.9),
                                     ActionChoice(hop(env, "a", "b"), 0, 0.9), ActionChoice(0, 0, 0.9)])
        result = run_nav_episode(episode(), env, model, ListPlanner(["go"], replans=["go"]), BacktrackingController(5))
        return result.trajectory, result.metrics["TL"], result.stopped_by

    counted, tl_counted, stop_counted = run(True)
    free, tl_free, stop_free = run(False)
    assert counted == [VP[k] for k in "srsa"] and stop_counted is NavStop.BUDGET
    assert free == [VP[k] for k in "srsab"] and stop_free is NavStop.BUDGET
    assert tl_counted == pytest.approx(6.0) and tl_free == pytest.approx(7.5)   # the walk back is in TL


def test_a_backtrack_on_the_budgets_last_move_is_the_budget_ending_not_a_re_plan(data: Path) -> None:

    # R falls below x on move 2 of a 2-move budget: nothing is left to retry with.
    env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=2, walk_back_in_budget=False)
    env.reset(episode())
    model = RecordingModel([ActionChoice(hop(env, "s", "a"), 0, 0.9, stop_p=0.6),
                            ActionChoice(hop(env, "a", "b"), 0, 0.1, stop_p=0.1), ActionChoice(0, 0, 0.9, stop_p=0.1)])
    planner = ListPlanner(["go"], replans=["go"])
    result = run_nav_episode(episode(), env, model, planner, BacktrackingController(5), rewind=Rewind.BEST_STOP)
    assert result.backtracks == 0 and result.replans == 0 and result.stopped_by is NavStop.BUDGET
    assert result.attempts[-1].outcome == "cut" and not any(c[0] == "replan" for c in planner.calls)
    # The rewind still runs: back to s, where STOP was likeliest (0.6).
    assert result.trajectory == [VP[k] for k in "sabas"] and result.rewound == 2


def test_a_subtask_may_use_the_whole_move_budget_and_ends_by_it(data: Path) -> None:
    # 18 moves back and forth with R high and S low: --max-moves 18 is the limit, not a fixed 15 per subtask.
    env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=18)
    env.reset(episode())
    there, back = hop(env, "s", "a"), hop(env, "a", "s")
    model = ScriptedActionModel([ActionChoice(there if i % 2 == 0 else back, 0, 0.9) for i in range(20)])
    result = run_nav_episode(episode(), env, model, ListPlanner(["go"]), BacktrackingController(5))
    assert len(result.trajectory) == 19 and result.stopped_by is NavStop.BUDGET
    assert result.attempts[-1].outcome == "cut"


def test_a_best_stop_rewind_walks_back_to_where_stop_was_likeliest_when_the_budget_ends(data: Path) -> None:

    def run(rewind: Rewind, at_end: float | None = 0.2, walk_back_in_budget: bool = False):  # type: ignore[no-untyped-def]
        env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=3, walk_back_in_budget=walk_back_in_budget)
        env.reset(episode())
        # Decided at s (STOP 0.1), a (0.7), b (0.3); the budget ends at c, where the model is asked once more.
        model = RecordingModel([ActionChoice(hop(env, "s", "a"), 0, 0.8, stop_p=0.1),
                                ActionChoice(hop(env, "a", "b"), 0, 0.8, stop_p=0.7),
                                ActionChoice(hop(env, "b", "c"), 0, 0.8, stop_p=0.3),
                                ActionChoice(0, 0, 0.8, stop_p=at_end)])
        result = run_nav_episode(episode(), env, model, ListPlanner(["go"]), BacktrackingController(5), rewind=rewind)
        return result, model

    off, off_model = run(Rewind.OFF)
    assert off.trajectory == [VP[k] for k in "sabc"] and off.rewound == 0 and len(off_model.calls) == 3
    on, on_model = run(Rewind.BEST_STOP)
    assert on.stopped_by is NavStop.BUDGET
    assert on.trajectory == [VP[k] for k in "sabcba"] and on.rewound == 2
    assert on_model.calls[3] == ("go", 3, frozenset())                  # asked at c with the live path's history
    assert on.metrics["TL"] == pytest.approx(off.metrics["TL"] + 2 * 1.5)   # the walk back is in TL
    assert run(Rewind.BEST_STOP, at_end=0.9)[0].trajectory == [VP[k] for k in "sabc"]   # c itself is best: stays
    # With the walk back in the budget the spent budget keeps the agent where it is.
    counted, _ = run(Rewind.BEST_STOP, walk_back_in_budget=True)
    assert counted.trajectory == [VP[k] for k in "sabc"] and counted.rewound == 0


def test_a_rewind_reads_only_viewpoints_where_stop_was_allowed_and_never_follows_a_stop(data: Path) -> None:

    env = Mp3dGraphEnvironment(Mp3dWorld(data), max_moves=3, walk_back_in_budget=False)
    env.reset(episode())
    # STOP ruled out everywhere but at b (REVERIE's target gate): back to b, however low its probability.
    gated = RecordingModel([ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "b"), 0, 0.8),
                            ActionChoice(hop(env, "b", "c"), 0, 0.8, stop_p=0.05), ActionChoice(0, 0, 0.8)])
    result = run_nav_episode(episode(), env, gated, ListPlanner(["go"]), BacktrackingController(5),
                             rewind=Rewind.BEST_STOP)
    assert result.trajectory == [VP[k] for k in "sabcb"] and result.rewound == 1
    silent = RecordingModel([ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "b"), 0, 0.8),
                             ActionChoice(hop(env, "b", "c"), 0, 0.8), ActionChoice(0, 0, 0.8)])
    env.reset(episode())
    none = run_nav_episode(episode(), env, silent, ListPlanner(["go"]), BacktrackingController(5),
                           rewind=Rewind.BEST_STOP)
    assert none.trajectory == [VP[k] for k in "sabc"] and none.rewound == 0     # no STOP probability: no rewind
    stopper = RecordingModel([ActionChoice(hop(env, "s", "a"), 0, 0.8, stop_p=0.9),
                              ActionChoice(None, 1, 0.8, stop=True, stop_p=0.4)])
    env.reset(episode())
    stopped = run_nav_episode(episode(), env, stopper, ListPlanner(["go"]), BacktrackingController(5),
                              rewind=Rewind.BEST_STOP)
    assert stopped.stopped_by is NavStop.STOP and stopped.trajectory == [VP[k] for k in "sa"]


def test_the_rewind_needs_the_free_walk_back_and_is_reported(data: Path) -> None:
    with pytest.raises(BadInput, match="needs walk_back_in_budget false"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", rewind="best-stop", walk_back_in_budget=True)
    with pytest.raises(ValidationError, match="rewind"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", rewind="best-r")
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", rewind="best-stop",
                                            baselines=False, progress=False))
    # The heuristic reports no STOP probability: asked for, the rewind never moves it.
    assert (out["rewind"], out["rewinds"], out["rewind_moves"]) == ("best-stop", 0, 0)


def test_the_backtrack_audit_pairs_each_episode_with_a_run_without_backtracking(env: Mp3dGraphEnvironment) -> None:
    from evaluation.nav_backtracks import BacktrackAudit, attempt_spans

    # With backtracking the on-course first move s -> a (R below x) is abandoned, the retry goes to r
    # and stops there; without backtracking the same first move goes on to b (1.5 m from c: a success).
    ahead, right, on = hop(env, "s", "a"), hop(env, "s", "r"), hop(env, "a", "b")
    stop = ActionChoice(None, 1, 0.9, stop=True)
    retry_right = ScriptedActionModel([ActionChoice(ahead, 0, 0.1), ActionChoice(right, 0, 0.9), stop])
    with_bt = run_nav_episode(episode(), env, retry_right, ListPlanner(["go"], replans=["go"]),
                              BacktrackingController(3))
    assert with_bt.trajectory == [VP[k] for k in "sasr"]
    assert attempt_spans(with_bt) == [(0, 1), (2, 3)]
    go_on = ScriptedActionModel([ActionChoice(ahead, 0, 0.1), ActionChoice(on, 0, 0.9), stop])
    without = run_nav_episode(episode(), env, go_on, ListPlanner(["go"]), BacktrackingController(3, backtracking=False))
    assert without.trajectory == [VP[k] for k in "sab"]
    audit = BacktrackAudit()
    audit.add(episode(), env, with_bt, without)
    out = audit.as_dict(paired=True)
    assert (out["backtracks"], out["on_course"], out["walked_back_moves"]) == (1, 1, 1)
    assert out["reasons"] == {"r_below_threshold": 1}
    assert (out["paired"]["broken"], out["paired"]["recovered"], out["paired"]["net"]) == (1, 0, -1)
    # R on the run without backtracking: both moves (s -> a, a -> b) brought the agent closer.
    assert (out["paired"]["own_moves"], out["paired"]["own_closer_share"]) == (2, 1.0)
    assert out["by_step"] == {"1": {"backtracks": 1, "on_course": 1}}
    assert out["by_order"] == {"1": {"backtracks": 1, "on_course": 1}}
    own = out["paired"]["own_by_step"]
    assert set(own) == {"1", "2"} and own["1"]["moves"] == 1 and own["1"]["closer_share"] == 1.0
    assert own["1"]["r_mean"] == 0.1 and own["1"]["r_below"] == {"0.05": 0.0, "0.10": 0.0, "0.15": 1.0, "0.25": 1.0}
    assert own["2"]["r_below"]["0.25"] == 0.0
    assert without.attempts[0].readings == (0.1, 0.9)
    # One class only (every move closer, the episode a success): no AUC anywhere.
    assert own["1"]["r_auc"] is None and own["2"]["r_auc_success"] is None
    assert out["paired"]["r_auc_within_move"] is None
    assert audit.moves() == [
        {"instr_id": "1_0", "move": 1, "viewpoint": VP["a"], "r": 0.1, "closer": True, "on_course": True,
         "success": True},
        {"instr_id": "1_0", "move": 2, "viewpoint": VP["b"], "r": 0.9, "closer": True, "on_course": True,
         "success": True},
    ]


def test_the_within_move_auc_compares_only_moves_of_the_same_index() -> None:
    from evaluation.nav_backtracks import _within_auc

    # Move 1: R high on every move (closer or not), move 2 low on every move; within each index R
    # ranks the closer move first, while pooled the index's level decides (move 1's bad move beats
    # move 2's good one).
    steps = [1, 1, 2, 2]
    r = [0.9, 0.8, 0.2, 0.1]
    closer = [True, False, True, False]
    assert _within_auc(steps, r, closer) == 1.0
    assert _within_auc([*steps, 3], [*r, 0.5], [*closer, True]) == 1.0      # a one-class index adds no pair
    assert _within_auc(steps, r, closer, only=(2,)) == 1.0
    assert _within_auc(steps, [0.8, 0.9, 0.1, 0.2], closer) == 0.0
    # Weighted by pairs: index 1 has 1 x 2 pairs all wrong, index 2 one pair right: 1/3.
    assert _within_auc([1, 1, 1, 2, 2], [0.1, 0.5, 0.6, 0.9, 0.1], [True, False, False, True, False]) == 0.3333
    assert _within_auc([1], [0.5], [True]) is None


def test_threshold_by_move_is_checked_reported_and_read_from_the_cli(data: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from cli.main import main

    with pytest.raises(BadInput, match="not both"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", threshold=0.2, threshold_by_move=(0.2,))
    with pytest.raises(BadInput, match="threshold_by_move must be"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", threshold_by_move=(0.2, 1.5))
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                            threshold_by_move=(0.25, 0.25, 0.6), progress=False, baselines=False))
    assert out["threshold_by_move"] == [0.25, 0.25, 0.6] and out["threshold"] == 0.25
    assert main(["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen",
                 "--set", "baselines=false", "--quiet", "--backtrack",
                 "--set", "threshold_by_move=[0.25,0.2,0.6]"]) == 0
    assert "x by move 0.25,0.2,0.6" in capsys.readouterr().out
    assert main(["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen", "--backtrack",
                 "--set", "threshold_by_move=[0.2,x]"]) == 2
    assert "threshold_by_move (from --set)" in capsys.readouterr().err


def test_audit_moves_needs_the_paired_audit_and_lists_its_moves(data: Path, tmp_path: Path) -> None:
    moves = tmp_path / "moves.json"
    with pytest.raises(BadInput, match="audit_moves needs"):
        run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                          progress=False, baselines=False), audit_moves=moves)
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                            audit=True, progress=False, baselines=False), audit_moves=moves)
    rows = json.loads(moves.read_text())
    assert len(rows) == out["backtrack_audit"]["paired"]["own_moves"]
    assert all(set(row) == {"instr_id", "move", "viewpoint", "r", "closer", "on_course", "success"} for row in rows)


def test_base_mode_is_the_whole_instruction_once() -> None:
    p = WholeInstructionPlanner()
    assert p.next("the route", None, (), None) == PlanStep("the route")
    assert p.next("the route", None, (PlanStep("the route"),), PlanStep("the route")).done
    assert p.replan("the route", None, (), None, PlanStep("the route"), "r_falling") == PlanStep("the route")


# --- the heuristic model ---

def test_heuristic_reads_direction_words_and_landmarks() -> None:
    r = read_subtask("Turn slightly left, then go up the stairs to the kitchen")
    assert [(c.kind, round(math.degrees(c.heading))) for c in r.cues] == [("turn", -45), ("up", 0)]
    assert any("sink" in g and "kitchen" in g for g in r.landmarks)  # a room matches its typical objects
    assert not any(c.kind == "turn" and c.heading > 0 for c in read_subtask("stop right there").cues)
    assert read_subtask("Wait there.").only_stop
    assert landmark_match(read_subtask("walk to the sofa").landmarks, ["sofa", "lamp"]) == 1.0
    assert landmark_match(read_subtask("walk to the sofa").landmarks, ["coffee table"]) == 0.0


@pytest.mark.parametrize(("text", "degrees"), [("turn left", -90), ("turn right", 90), ("walk straight", 0),
                                               ("walk toward the sofa", 90), ("go to the kitchen", -90)])
def test_heuristic_first_move_follows_the_words(env: Mp3dGraphEnvironment, text: str, degrees: float) -> None:
    obs = env.reset(episode())
    choice = HeuristicActionModel(1.4).act(obs, text, text, [])
    assert choice.move == index_towards(obs, degrees) and choice.s == 0


def test_heuristic_r_is_low_against_the_words_and_s_when_the_landmark_is_around(env: Mp3dGraphEnvironment) -> None:
    model = HeuristicActionModel(1.4)
    obs = env.reset(episode())
    good = model.act(obs, "turn right", "", [])
    assert good.r > 0.5
    # At l, facing west, the only neighbour is behind: told to go straight on, nothing matches.
    obs = env.move(index_towards(obs, -90))
    bad = model.act(obs, "walk straight to the bathroom", "", [])
    assert bad.r < 0.25
    env.reset(episode())
    for k in "abc":  # walk to c, where the coffee table is
        obs = env.move(env.state.graph.neighbours(env.state.trajectory[-1]).index(VP[k]))
    from services.agent.action_model import StepRecord
    history = [StepRecord(obs, ActionChoice(0, 0, 0.7))] * 3
    done = HeuristicActionModel(1.0).act(obs, "walk ahead and stop at the coffee table", "", history)
    assert (done.s, done.stop, done.move) == (1, True, None)


def test_heuristic_avoids_a_first_move_that_failed(env: Mp3dGraphEnvironment) -> None:
    obs = env.reset(episode())
    right = index_towards(obs, 90)
    assert HeuristicActionModel().act(obs, "turn right", "", [], avoid=frozenset({right})).move != right


# --- the baselines ---

def test_baselines(env: Mp3dGraphEnvironment) -> None:
    assert run_shortest(env, episode())["SR"] == 1.0
    assert run_stop(env, episode())["TL"] == 0.0
    a, b = run_random(env, episode(), seed=3), run_random(env, episode(), seed=3)
    assert a == b and a["moves"] <= 5
    env.reset(episode())
    assert forward_candidate(env) == index_towards(env.observation(), 0)
    env.turn(math.radians(45))   # 45 degrees off every neighbour: nothing within the 40 degree half-FOV
    assert forward_candidate(env) is None
    env.turn(math.radians(10))   # 35 degrees from r
    assert forward_candidate(env) == index_towards(env.observation(), 35)


# --- the HTTP planner client ---

def test_http_planner_speaks_the_planner_contract() -> None:
    seen: list[tuple[str, dict]] = []

    def handler(request: httpx.Request) -> httpx.Response:
        body = json.loads(request.content)
        seen.append((request.url.path, body))
        if len(seen) == 3:
            return httpx.Response(200, json={"subtask": None, "done": True, "candidates": [], "policy": "kg",
                                             "mode": "planS", "latency_ms": 1})
        return httpx.Response(200, json={"subtask": {"text": f"step {len(seen)}"}, "done": False,
                                         "candidates": [], "policy": "kg", "mode": "planS", "latency_ms": 1})

    client = PlannerClient("http://planner", transport=httpx.MockTransport(handler))
    p = HttpPlanner("http://planner", "r2r", "planS", "kg", client=client)
    first = p.next("route", None, (), None)
    assert first == PlanStep("step 1")
    assert p.replan("route", None, (), None, first, "r_falling") == PlanStep("step 2")
    assert p.replan("route", None, (), None, PlanStep("step 2"), "r_falling").done
    assert [s[0] for s in seen] == ["/v1/plan/next", "/v1/plan/replan", "/v1/plan/replan"]
    assert seen[0][1] == {"task": "route", "history": [], "mode": "planS", "dataset": "r2r", "k": 5, "policy": "kg"}
    assert seen[1][1]["failed_subtask"] == {"text": "step 1"} and seen[1][1]["earlier_failures"] == []
    assert seen[2][1]["earlier_failures"] == [{"text": "step 1"}]
    with pytest.raises(BadInput):
        HttpPlanner("http://planner", "r2r", "base")


# --- eval nav ---

def test_eval_nav_keys_and_bad_records_are_reported_and_skipped(data: Path) -> None:
    bad = [{"path_id": 2, "scan": "noSuchScan", "path": [VP["s"], VP["a"]], "heading": 0, "instructions": ["go"]},
           {"path_id": 3, "scan": SCAN, "path": [VP["s"], "f" * 32], "heading": 0, "instructions": ["go"]},
           {"path_id": 4, "scan": SCAN, "heading": 0, "instructions": ["go"]},
           "not a record", {"path_id": 1, "scan": SCAN, "path": [VP["s"], VP["a"]], "heading": 0,
                            "instructions": ["again"]}]
    items = json.loads((data / "r2r" / "R2R_val_seen.json").read_text()) + bad
    (data / "r2r" / "R2R_val_seen.json").write_text(json.dumps(items))
    episodes, read_errors = read_episodes(data, "r2r", "val_seen")
    assert len(episodes) == 4 and len(read_errors) == 3
    assert "missing key 'path'" in read_errors[0] and "repeats an earlier record" in read_errors[2]
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", progress=False),
                             AgentSettings(_env_file=None))  # type: ignore[call-arg]
    assert out["episodes"] == 2 and out["errors"] == 5
    text = "\n".join(out["error_samples"])
    for record in ("record 4", "record #4", "2_0", "3_0", "noSuchScan", "f" * 32):
        assert record in text
    assert "R2R_val_seen.json" in text
    keys = {"episodes", "sr", "spl", "ne", "tl", "osr", "backtracks", "replans"}
    assert keys <= set(out) and set(out["baselines"]) == {"shortest", "random", "stop"}
    assert all(keys <= set(v) for v in out["baselines"].values())
    assert out["baselines"]["shortest"]["sr"] == 1.0 and out["baselines"]["stop"]["tl"] == 0.0


def test_malformed_train_records_are_reported_by_the_priors_never_a_traceback(data: Path) -> None:
    from evaluation.nav_priors import train_priors

    # The train split feeds D_avg and moves per clause: a bad record there is named in the run's output.
    for name, bad in (("reverie/REVERIE_train.json", [{"id": "9_9", "scan": SCAN, "heading": 0, "objId": 7,
                                                      "instructions": ["go"]}, None]),
                      ("r2r/R2R_train.json", [{"path_id": 99, "scan": SCAN, "heading": 0, "instructions": ["go"]}])):
        items = json.loads((data / name).read_text()) + bad
        (data / name).write_text(json.dumps(items))
    train_priors.cache_clear()
    for dataset in ("reverie", "r2r"):
        out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset=dataset, split="val_seen", progress=False),
                                 AgentSettings(_env_file=None))  # type: ignore[call-arg]
        assert out["errors"] == 0 and out["train_split_errors"] >= 1
        assert all("_train.json" in line for line in out["train_split_error_samples"])
        assert "records of the train split skipped" in format_table(out)
    assert any("9_9" in line for line in train_priors(data, "reverie").skipped)
    train_priors.cache_clear()


def test_eval_nav_reverie_on_the_hand_made_world(data: Path) -> None:
    written = data / "trajectories.json"
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="reverie", split="val_seen", progress=False,
                                            backtrack=True),
                             AgentSettings(_env_file=None), trajectories=written)  # type: ignore[call-arg]
    assert out["episodes"] == 1 and out["errors"] == 0 and out["target_unseen_at_goal"] == 0
    (row,) = json.loads(written.read_text())
    assert row["instr_id"] == "1_7_0" and row["trajectory"][0] == [VP["s"], 0.0, 0.0]
    assert out["baselines"]["shortest"]["sr"] == 1.0
    with pytest.raises(ValidationError, match="dataset"):
        NavEvalOptions(data_dir=data, dataset="alfred", split="val_seen")
    # A target no box of the goal viewpoint holds: the episode runs, and the output says it cannot succeed.
    items = json.loads((data / "reverie" / "REVERIE_val_seen.json").read_text())
    items.append({**items[0], "id": "2_999", "objId": 999})
    (data / "reverie" / "REVERIE_val_seen.json").write_text(json.dumps(items))
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="reverie", split="val_seen", progress=False,
                                            baselines=False), AgentSettings(_env_file=None))  # type: ignore[call-arg]
    assert out["episodes"] == 2 and out["target_unseen_at_goal"] == 1 and out["target_unseen_samples"] == ["2_999_0"]
    assert "1 episodes cannot succeed" in format_table(out)


def test_the_cli_runs_eval_nav_and_prints_json(data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cli.main import main

    assert main(["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen", "--json",
                 "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 2 and out["mode"] == "base" and out["baselines"]["shortest"]["sr"] == 1.0
    assert main(["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen", "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "baseline shortest" in table and "eventnav heuristic base" in table
    assert main(["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_unknown"]) == 2
    assert "val_unknown" in capsys.readouterr().err


def test_the_cli_walks_back_off_the_budget_unless_told(data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cli.main import main

    args = ["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen", "--quiet",
            "--set", "baselines=false"]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["walk_back_in_budget"] is False
    assert main([*args, "--json", "--set", "walk_back_in_budget=true"]) == 0
    assert json.loads(capsys.readouterr().out)["walk_back_in_budget"] is True
    assert main(args) == 0
    assert "(walks back not in it)" in capsys.readouterr().out


class RecordingModel(ScriptedActionModel):
    """A scripted model that also keeps each observation it was shown."""

    def __init__(self, script: list[ActionChoice]) -> None:
        super().__init__(script)
        self.seen: list[NavObservation] = []

    def act(self, observation, subtask, instruction, history, avoid=frozenset()):  # type: ignore[no-untyped-def]
        self.seen.append(observation)
        return super().act(observation, subtask, instruction, history, avoid)


def test_a_best_r_retry_returns_to_where_r_was_highest_and_resumes_there(env: Mp3dGraphEnvironment) -> None:

    # s -> a (R 0.8), a -> u (R 0.1: backtrack). R was highest at a (0.8 > the start's 0.5): walk back
    # u -> a only, keep s -> a as the retry's history, avoid a -> u there; then a -> b and stop.
    script = [ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "u"), 0, 0.1),
              ActionChoice(hop(env, "a", "b"), 0, 0.9), ActionChoice(None, 1, 0.9, stop=True)]
    model = RecordingModel(script)
    result = run_nav_episode(episode(), env, model, ListPlanner(["go"], replans=["go"]), BacktrackingController(3),
                             retry=Retry.BEST_R)
    assert result.trajectory == [VP[k] for k in "sauab"]
    assert [(a.outcome, a.actions, a.walked_back, a.decisions) for a in result.attempts] == [
        ("backtracked", 2, 1, 2), ("stopped", 1, 0, 2)]
    assert result.attempts[1].readings == (0.9,)
    assert model.calls[2] == ("go", 1, frozenset({hop(env, "a", "u")}))   # resumes with its history, avoids a -> u
    assert model.calls[3] == ("go", 2, frozenset())                         # only at the retry's first decision
    # Without restore_heading the agent stands at a facing u's way back (south): b is behind it.
    assert abs(math.degrees(model.seen[2].candidates[hop(env, "a", "b")].heading)) == pytest.approx(180, abs=1)

    # The start rule on the same script: back to s (2 moves), the failed first move s -> a avoided there.
    start_model = RecordingModel(script)
    start = run_nav_episode(episode(), env, start_model, ListPlanner(["go"], replans=["go"]),
                            BacktrackingController(3))
    assert start.trajectory[:5] == [VP[k] for k in "sauas"]
    assert start_model.calls[2] == ("go", 0, frozenset({hop(env, "s", "a")}))


def test_restore_heading_faces_the_way_the_agent_first_faced_there(env: Mp3dGraphEnvironment) -> None:

    script = [ActionChoice(hop(env, "s", "a"), 0, 0.8), ActionChoice(hop(env, "a", "u"), 0, 0.1),
              ActionChoice(hop(env, "a", "b"), 0, 0.9), ActionChoice(None, 1, 0.9, stop=True)]
    model = RecordingModel(script)
    result = run_nav_episode(episode(), env, model, ListPlanner(["go"], replans=["go"]), BacktrackingController(3),
                             retry=Retry.BEST_R, restore_heading=True)
    assert result.trajectory == [VP[k] for k in "sauab"]
    # Back at a, it faces north again, as when it arrived from s: b is straight ahead; turning moves nothing.
    assert math.degrees(model.seen[2].candidates[hop(env, "a", "b")].heading) == pytest.approx(0, abs=1)
    assert result.metrics["moves"] == 4

    # The start rule: back at s it faces the episode's heading (0), not west (where it came from r).
    right = RecordingModel([ActionChoice(hop(env, "s", "r"), 0, 0.1), ActionChoice(None, 1, 0.9, stop=True)])
    run_nav_episode(episode(), env, right, ListPlanner(["go"], replans=["go"]), BacktrackingController(3),
                    restore_heading=True)
    assert math.degrees(right.seen[1].candidates[hop(env, "s", "a")].heading) == pytest.approx(0, abs=1)


def test_retrace_walks_back_only_along_edges(env: Mp3dGraphEnvironment) -> None:
    env.reset(episode())
    env.move(hop(env, "s", "a"))
    with pytest.raises(ValueError, match="not a neighbour"):
        env.retrace([VP["c"]])
    assert env.retrace([VP["s"]]) == 1 and env.trajectory == [VP[k] for k in "sas"]


def test_a_start_unvisited_retry_never_steps_back_onto_visited_viewpoints(env: Mp3dGraphEnvironment) -> None:

    # s -> r (R 0.1: backtrack), back to s; the retry goes s -> a -> b and stops. On the retry every
    # candidate leading to a visited viewpoint is avoided (r and s), on the first attempt none is.
    script = [ActionChoice(hop(env, "s", "r"), 0, 0.1), ActionChoice(hop(env, "s", "a"), 0, 0.8),
              ActionChoice(hop(env, "a", "b"), 0, 0.9), ActionChoice(None, 1, 0.9, stop=True)]
    model = ScriptedActionModel(script)
    result = run_nav_episode(episode(), env, model, ListPlanner(["go"], replans=["go"]), BacktrackingController(3),
                             retry=Retry.UNVISITED)
    assert result.trajectory == [VP[k] for k in "srsab"]
    assert [avoid for _, _, avoid in model.calls] == [
        frozenset(), frozenset({hop(env, "s", "r")}), frozenset({hop(env, "a", "s")}), frozenset({hop(env, "b", "a")})]
    # Where every candidate was visited, nothing more is avoided (r's only neighbour is s).
    from services.agent.environments.mp3d_navigation import _unvisited_only

    env.reset(episode())
    env.move(hop(env, "s", "r"))
    assert _unvisited_only(env.observation(), frozenset()) == frozenset()


def test_done_needs_target_defaults_on_for_reverie_with_a_learned_model(data: Path) -> None:
    from evaluation.nav import done_gate

    def opts(dataset: str, mode: str = "base", asked: bool | None = None) -> NavEvalOptions:
        return NavEvalOptions(data_dir=data, dataset=dataset, split="val_seen", mode=mode, done_needs_target=asked)

    assert done_gate(opts("reverie"), learned=True)
    assert not done_gate(opts("reverie"), learned=False)               # the heuristic has no such rule
    assert not done_gate(opts("r2r"), learned=True)
    assert done_gate(opts("reverie", "planF"), learned=True)           # plan modes too (hold-out planD +3.5)
    assert not done_gate(opts("reverie", "planF"), learned=False)
    assert not done_gate(opts("reverie", asked=False), learned=True)   # --no-done-needs-target
    assert done_gate(opts("r2r", asked=True), learned=True)
    with pytest.raises(BadInput, match="needs a learned model"):
        done_gate(opts("r2r", asked=True), learned=False)


def load_script(name: str) -> Any:
    """A module of scripts/ (not a package), loaded from its file."""
    import importlib.util

    script = Path(__file__).parents[3] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_target_reader_accuracy_counts_goals_whose_target_the_head_names(data: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    module = load_script("target_reader_accuracy")
    assert module.main(["--data", str(data), "--split", "val_seen", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # "... wipe the coffee table": object 7 at the goal is a "coffee#table".
    assert (out["goals"], out["head_names_target"], out["phrase_word_names_target"]) == (1, 1.0, 1.0)


def test_nav_failures_reads_where_an_episode_ended(data: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    nav_failures = load_script("nav_failures")
    world = Mp3dWorld(data)
    ep = episode("Go to the living room and wipe the coffee table", "reverie")
    facts = nav_failures.episode_facts(world, ep, [VP[k] for k in "sabc"])      # ends at c, where 7 is seen
    assert facts["success"] and facts["reached_ever"] and facts["target_word_at_stop"]
    assert facts["moves"] == 3 and facts["final_m"] == 0.0 and facts["closer_share"] == 1.0
    lost = nav_failures.episode_facts(world, ep, [VP[k] for k in "srsl"])
    assert not lost["success"] and lost["revisits"] == 1 and lost["closest_m"] == pytest.approx(5.0)
    summary = nav_failures.summarise([facts, lost], budget=3)
    assert summary["all"]["success"] == 0.5 and summary["failures"]["ended_on_budget"] == 1.0
    walks = tmp_path / "traj.json"
    walks.write_text("not json")
    assert nav_failures.main(["--data", str(data), "--dataset", "reverie", "--split", "val_seen",
                              "--trajectories", str(walks)]) == 2
    assert "is not an eval nav --trajectories file" in capsys.readouterr().err
    # --against: the same episode paired across two runs (won here, lost there, both, neither).
    win, lose = {ep.instr_id: [VP[k] for k in "sabc"]}, {ep.instr_id: [VP[k] for k in "srsl"]}
    assert nav_failures.compare(world, [ep], win, lose) == {
        "episodes": 1, "won": 1, "lost": 0, "both": 0, "neither": 0, "net": 1,
        "won_ids": [ep.instr_id], "lost_ids": []}
    assert nav_failures.compare(world, [ep], lose, win)["net"] == -1
    assert nav_failures.compare(world, [ep], win, win)["both"] == 1
    assert nav_failures.compare(world, [ep], lose, {})["episodes"] == 0          # not walked by both: left out


def test_a_least_sure_retry_returns_to_the_smallest_margin_and_resumes_there(env: Mp3dGraphEnvironment) -> None:

    # s -> a (margin 0.6), a -> b (margin 0.05, the least sure), b -> c (R 0.1: backtrack). Walk back
    # c -> b -> a, keep s -> a as the retry's history, avoid a -> b there; then a -> u and stop.
    def script(margins: tuple[float | None, ...]) -> list[ActionChoice]:
        moves = [hop(env, "s", "a"), hop(env, "a", "b"), hop(env, "b", "c")]
        rs = [0.8, 0.7, 0.1]
        return [*(ActionChoice(m, 0, r, margin=g) for m, r, g in zip(moves, rs, margins, strict=True)),
                ActionChoice(hop(env, "a", "u"), 0, 0.9, margin=0.5), ActionChoice(None, 1, 0.9, stop=True)]

    def run(margins: tuple[float | None, ...], below: float | None = None) -> tuple[list[str], ScriptedActionModel]:
        model = ScriptedActionModel(script(margins))
        result = run_nav_episode(episode(), env, model, ListPlanner(["go"], replans=["go"]),
                                 BacktrackingController(3), retry=Retry.LEAST_SURE, least_sure_below=below)
        return result.trajectory, model

    trajectory, model = run((0.6, 0.05, 0.4))
    assert trajectory == [VP[k] for k in "sabcbau"]
    assert model.calls[3] == ("go", 1, frozenset({hop(env, "a", "b")}))    # resumes with its history, avoids a -> b
    # Below m only: 0.05 is not below 0.01, so the start rule (back to s, avoid s -> a).
    trajectory, model = run((0.6, 0.05, 0.4), below=0.01)
    assert trajectory[:7] == [VP[k] for k in "sabcbas"]
    assert model.calls[3] == ("go", 0, frozenset({hop(env, "s", "a")}))
    trajectory, model = run((0.6, 0.05, 0.4), below=0.1)                   # 0.05 < 0.1: there
    assert model.calls[3] == ("go", 1, frozenset({hop(env, "a", "b")}))
    # A model without margins (heuristic, scripted) falls back to the start rule; ties go to the earliest.
    _, model = run((None, None, None))
    assert model.calls[3] == ("go", 0, frozenset({hop(env, "s", "a")}))
    _, model = run((0.2, 0.2, 0.2))
    assert model.calls[3] == ("go", 0, frozenset({hop(env, "s", "a")}))


def test_least_sure_below_needs_the_least_sure_retry(data: Path) -> None:
    with pytest.raises(BadInput, match="needs retry least-sure"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", least_sure_below=0.1)
    with pytest.raises(ValidationError, match="least_sure_below"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", retry="least-sure", least_sure_below=2.0)
    with pytest.raises(ValueError, match="margin"):
        ActionChoice(0, 0, 0.5, margin=1.5)


@pytest.mark.parametrize("given, flag", [({"threshold": 0.3}, "threshold"), ({"audit": True}, "audit"),
                                         ({"retry": "best-r"}, "retry"), ({"max_backtracks": 2}, "max_backtracks"),
                                         ({"backtrack_rule": "cautious"}, "backtrack_rule"),
                                         ({"r_reading": "policy"}, "r_reading"),
                                         ({"ensemble_r": "min"}, "ensemble_r"),
                                         ({"threshold_by_move": (0.2, 0.3)}, "threshold_by_move")])
def test_options_that_only_shape_backtracking_are_refused_without_it(data: Path, given: dict[str, Any],
                                                                     flag: str) -> None:
    # Without --backtrack R is never read: the option would change nothing and still be echoed in the JSON.
    with pytest.raises(BadInput, match=f"{flag}.*turn backtrack on too"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", **given)
    NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True, **given)


def test_r_options_that_would_be_ignored_together_and_bad_numbers_are_refused(data: Path, tmp_path: Path) -> None:
    base = {"data_dir": data, "dataset": "r2r", "split": "val_seen", "backtrack": True}
    with pytest.raises(BadInput, match="ensemble_r combines"):
        NavEvalOptions(**base, r_reading="back", ensemble_r="min")
    for extra in ({"r_reading": "policy"}, {"ensemble_r": "min"}):
        with pytest.raises(BadInput, match="oracle_r replaces R"):
            NavEvalOptions(**base, oracle_r=True, **extra)
    for threshold in (-0.1, 5.0):
        with pytest.raises(ValidationError, match="threshold"):
            NavEvalOptions(**base, threshold=threshold)
    for moves in (0, -3):
        with pytest.raises(ValidationError, match="max_moves"):
            NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", max_moves=moves)
    # An output file whose folder is missing is refused before the episodes run, not after.
    with pytest.raises(BadInput, match="its folder does not exist"):
        run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", progress=False),
                           trajectories=tmp_path / "no" / "t.json")


def test_backtrack_limits_are_checked_and_reported(data: Path) -> None:
    with pytest.raises(ValidationError, match="backtrack_max_step"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack_max_step=0)
    with pytest.raises(ValidationError, match="max_backtracks"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", max_backtracks=-1)
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                            audit=True, backtrack_max_step=3, max_backtracks=1, progress=False,
                                            baselines=False))
    assert (out["backtrack_max_step"], out["max_backtracks"]) == (3, 1)
    assert "by_step" in out["backtrack_audit"] and "own_by_step" in out["backtrack_audit"]["paired"]


def test_the_backtrack_rule_is_cautious_for_a_learned_model_on_reverie_and_the_papers_elsewhere(data: Path) -> None:
    from evaluation.nav import backtrack_rule

    def opts(dataset: str, **kw: Any) -> NavEvalOptions:
        return NavEvalOptions(data_dir=data, dataset=dataset, split="val_seen", backtrack=True, **kw)

    paper, cautious = BACKTRACK_RULES["paper"], BACKTRACK_RULES["cautious"]
    assert backtrack_rule(opts("r2r"), learned=True) == paper
    assert (paper.retry, paper.max_step, paper.max_backtracks) == ("start", None, None)  # the paper's rule as is
    assert backtrack_rule(opts("reverie"), learned=True) == cautious
    assert (cautious.retry, cautious.max_step, cautious.max_backtracks) == ("start-unvisited", 2, 1)
    assert backtrack_rule(opts("reverie"), learned=False) == paper      # the heuristic's S and R are not learned
    assert backtrack_rule(opts("reverie", backtrack_rule="paper"), learned=True) == paper
    assert backtrack_rule(opts("r2r", backtrack_rule="cautious"), learned=True) == cautious
    # an explicit part overrides the rule's
    assert backtrack_rule(opts("reverie", retry="start", max_backtracks=3), learned=True) == \
        BacktrackRule("cautious", "start", max_step=2, max_backtracks=3)
    with pytest.raises(ValidationError, match="backtrack_rule"):
        opts("r2r", backtrack_rule="greedy")


def test_the_result_names_the_backtrack_rule_it_ran(data: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cli.main import main

    args = ["eval", "nav", "--data", str(data), "--dataset", "r2r", "--split", "val_seen", "--quiet",
            "--set", "baselines=false", "--backtrack"]
    assert main([*args, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["backtrack_rule"], out["retry"], out["backtrack_max_step"], out["max_backtracks"]) == \
        ("paper", "start", None, None)
    assert main([*args, "--json", "--preset", "cautious", "--set", "max_backtracks=2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["backtrack_rule"], out["retry"], out["backtrack_max_step"], out["max_backtracks"]) == \
        ("cautious", "start-unvisited", 2, 2)
    assert main([*args, "--preset", "cautious"]) == 0
    assert "backtrack rule cautious: x 0.25, retry start-unvisited, R judged on the first 2 moves" in \
        capsys.readouterr().out


def test_the_oracle_r_keeps_the_models_moves_and_reads_r_from_the_goal(env: Mp3dGraphEnvironment,
                                                                       data: Path) -> None:
    from evaluation.nav_oracle import HIGH, LOW, OracleR

    # The model's own R says the wrong turn s -> r is fine (0.9) and the right one s -> a is failing
    # (0.1); the oracle reads the goal c instead: the wrong turn backtracks, the retry goes on.
    script = [ActionChoice(hop(env, "s", "r"), 0, 0.9), ActionChoice(hop(env, "s", "a"), 0, 0.1),
              ActionChoice(hop(env, "a", "b"), 0, 0.1), ActionChoice(None, 0, 0.1, stop=True)]
    inner = ScriptedActionModel(script)
    oracle = OracleR(inner, env)
    result = run_nav_episode(episode(), env, oracle, ListPlanner(["go"], replans=["go"]), BacktrackingController(5))
    assert result.trajectory == [VP[k] for k in "srsab"] and result.backtracks == 1
    assert result.attempts[0].readings == (LOW,) and result.attempts[1].readings == (HIGH, HIGH)
    assert oracle.name == "scripted+oracle-r" and len(inner.calls) == 4
    with pytest.raises(BadInput, match="turn backtrack on too"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", oracle_r=True)
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                            oracle_r=True, baselines=False, progress=False))
    assert out["oracle_r"] is True and out["model"].endswith("+oracle-r")
    assert "ORACLE R" in format_table(out)


def test_a_noisy_oracle_turns_readings_over_at_its_rate_and_repeats_itself(env: Mp3dGraphEnvironment,
                                                                          data: Path) -> None:
    from evaluation.nav_oracle import HIGH, LOW, OracleR

    # One wrong turn s -> r (truth LOW) and the way back r -> s (truth HIGH), over many episodes:
    # flipped with probability 0.3 each, the same way for the same seed.
    def readings(flip: float, seed: int) -> list[float]:
        oracle = OracleR(ScriptedActionModel([]), env, flip, seed)
        out = []
        for i in range(400):
            env.reset(replace(episode(), instr_id=f"{i}_0"))
            oracle.model = ScriptedActionModel([ActionChoice(hop(env, "s", "r"), 0, 0.5)])
            out.append(oracle.act(env.observation(), "go", "go", []).r)
        return out

    assert set(readings(0.0, 0)) == {LOW}
    noisy = readings(0.3, 0)
    assert 0.22 < noisy.count(HIGH) / len(noisy) < 0.38 and set(noisy) == {LOW, HIGH}
    assert noisy == readings(0.3, 0) and noisy != readings(0.3, 1)
    with pytest.raises(ValueError, match="flip probability"):
        OracleR(ScriptedActionModel([]), env, 1.5)
    with pytest.raises(BadInput, match="it needs oracle_r"):
        NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True, oracle_flip=0.2)
    out = run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", backtrack=True,
                                            oracle_r=True, oracle_flip=0.2, baselines=False, progress=False))
    assert out["oracle_flip"] == 0.2 and "probability 0.2" in format_table(out)
