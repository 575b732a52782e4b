"""The ALFRED subgoal replay environment and the episode loop, on real ALFRED trajectories."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import pytest

from kg_schema.graph import Dataset
from kg_schema.records import TaskRecord
from services.agent.backtracking import BacktrackingController, Reason
from services.agent.environments.alfred_replay import (
    ENVIRONMENT_NAME,
    AlfredReplayEnvironment,
    SignalNoise,
    gold_subgoals,
)
from services.agent.environments.base import SubtaskOutcome
from services.agent.episode import PlanStep, StopReason, run_episode
from services.agent.metrics import alfred_summary

ALFRED_W = 9  # ceil(8.26), the paper's ALFRED window


def step_of(sub) -> PlanStep:
    return PlanStep(text=sub.text, action=sub.action, args=sub.args)


def gold_plan(task: TaskRecord) -> list[PlanStep]:
    return [step_of(s) for s in gold_subgoals(task)]


class ScriptedPlanner:
    """Proposes a fixed script; on re-plan gives `corrections[position]` if any, else repeats the
    failed subtask (a planner that cannot correct itself)."""

    def __init__(self, script: list[PlanStep], corrections: dict[int, PlanStep] | None = None) -> None:
        self.script = script
        self.corrections = corrections or {}
        self.position = 0
        self.calls: list[tuple[str, int, str | None]] = []

    def next(self, task: str, caption: str | None, history: Sequence[PlanStep],
             last_subtask: PlanStep | None) -> PlanStep:
        assert last_subtask == (history[-1] if history else None)
        self.position = len(history)
        self.calls.append(("next", len(history), None))
        if self.position >= len(self.script):
            return PlanStep(text="done", done=True)
        return self.script[self.position]

    def replan(self, task: str, caption: str | None, history: Sequence[PlanStep],
               last_subtask: PlanStep | None, failed_subtask: PlanStep, reason: str) -> PlanStep:
        self.calls.append(("replan", len(history), reason))
        return self.corrections.get(len(history), failed_subtask)


def wrong_at(task: TaskRecord, index: int) -> tuple[list[PlanStep], PlanStep]:
    plan = gold_plan(task)
    correct = plan[index]
    plan[index] = PlanStep(text="go to the garbage can", action="GotoLocation", args=("garbagecan",))
    assert plan[index].args != correct.args
    return plan, correct


def controller(backtracking: bool = True) -> BacktrackingController:
    return BacktrackingController(window=ALFRED_W, threshold=0.25, backtracking=backtracking)


def expert_length_from_json(task: TaskRecord) -> int:
    return len(json.loads(Path(task.file).read_text())["plan"]["low_actions"])


def test_gold_plan_succeeds_with_expert_path_length(alfred_tasks: list[TaskRecord]) -> None:
    results = []
    for task in alfred_tasks:
        env = AlfredReplayEnvironment()
        result = run_episode(ScriptedPlanner(gold_plan(task)), env, task, controller())
        m = result.metrics
        assert result.success and result.stopped_by is StopReason.PLANNER_DONE
        assert (m["SR"], m["GC"], m["PLWSR"], m["PLWGC"]) == (1.0, 1.0, 1.0, 1.0)
        assert m["path_length"] == m["expert_path_length"] == expert_length_from_json(task) == result.actions
        assert m["environment"] == ENVIRONMENT_NAME
        assert result.replans == 0
        assert result.history == gold_plan(task)
        assert all(a.outcome is SubtaskOutcome.DONE for a in result.attempts)
        results.append(m)
    assert {t.split for t in alfred_tasks} == {"train", "valid_seen"}
    summary = alfred_summary(results)
    assert (summary["SR"], summary["GC"], summary["PLWSR"]) == (1.0, 1.0, 1.0)
    assert summary["environment"] == [ENVIRONMENT_NAME]


def test_environment_names_itself() -> None:
    assert "not the AI2-THOR simulator" in ENVIRONMENT_NAME
    assert "not the AI2-THOR simulator" in (AlfredReplayEnvironment.__doc__ or "")


def test_noop_is_not_a_subgoal(alfred_tasks: list[TaskRecord]) -> None:
    task = next(t for t in alfred_tasks if t.subtasks[-1].action == "NoOp")
    env = AlfredReplayEnvironment()
    env.reset(task)
    assert env.measure()["total"] == len(task.subtasks) - 1


def test_wrong_subgoal_corrected_on_replan_succeeds_with_a_longer_path(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    index = next(i for i, s in enumerate(gold_subgoals(task)) if i > 0 and (s.n_actions or 0) >= 4)
    plan, correct = wrong_at(task, index)
    planner = ScriptedPlanner(plan, corrections={index: correct})
    result = run_episode(planner, AlfredReplayEnvironment(), task, controller())

    m = result.metrics
    assert result.success and m["SR"] == 1.0 and m["GC"] == 1.0
    assert result.replans == 1
    failed = result.attempts[index]
    assert failed.outcome is SubtaskOutcome.BACKTRACKED and failed.step == plan[index]
    assert failed.reason in {Reason.R_BELOW_THRESHOLD.value, Reason.R_FALLING.value}
    assert result.attempts[index + 1].replan and result.attempts[index + 1].step == correct
    assert result.history == gold_plan(task)  # the failed attempt is not in the history
    expert = m["expert_path_length"]
    assert m["path_length"] == expert + failed.actions
    assert m["PLWSR"] == pytest.approx(expert / (expert + failed.actions)) and m["PLWSR"] < 1.0
    assert ("replan", index, failed.reason) in planner.calls
    record = json.loads(json.dumps(result.as_dict()))
    assert record["environment"] == record["metrics"]["environment"] == ENVIRONMENT_NAME
    assert record["attempts"][index]["outcome"] == "backtracked" and record["replans"] == 1


@pytest.mark.parametrize(("budget", "spent", "reason"), [
    # R_i = 0.5 - i/16: R_4 = 0.25 is not failing, R_5 = 0.1875 < 0.25.
    (8, 5, Reason.R_BELOW_THRESHOLD),
    # R_i = 0.5 - i/80 stays above 0.25 until i = 21, but reading 10 is the 9th = W-th decrease.
    (40, 10, Reason.R_FALLING),
])
def test_wrong_subgoal_costs_exactly_what_the_rule_says(alfred_task_one: TaskRecord, budget: int, spent: int,
                                                        reason: Reason) -> None:
    task = alfred_task_one
    plan, correct = wrong_at(task, 2)
    env = AlfredReplayEnvironment(failure_budget=budget)
    result = run_episode(ScriptedPlanner(plan, {2: correct}), env, task, controller())
    assert result.success
    assert (result.attempts[2].actions, result.attempts[2].reason) == (spent, reason.value)
    assert result.actions == result.metrics["expert_path_length"] + spent


def test_one_wrong_subgoal_without_backtracking_fails(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    plan, correct = wrong_at(task, 2)
    result = run_episode(ScriptedPlanner(plan, {2: correct}), AlfredReplayEnvironment(), task,
                         controller(backtracking=False))
    m = result.metrics
    total = len(gold_subgoals(task))
    assert not result.success and m["SR"] == 0.0 and m["PLWSR"] == 0.0
    assert m["completed"] == 2 and m["GC"] == pytest.approx(2 / total)
    assert result.replans == 0 and result.stopped_by is StopReason.PLANNER_DONE
    assert result.attempts[2].outcome is SubtaskOutcome.EXHAUSTED
    # The wrong subtask ran its whole budget (the expert count of the subgoal due) before moving on.
    assert result.attempts[2].actions == gold_subgoals(task)[2].n_actions


def test_backtracking_with_a_planner_that_never_corrects_fails(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    plan, _ = wrong_at(task, 2)
    result = run_episode(ScriptedPlanner(plan), AlfredReplayEnvironment(), task, controller(),
                         max_subtasks=12)
    assert not result.success
    assert result.stopped_by is StopReason.MAX_SUBTASKS and len(result.attempts) == 12
    assert result.replans == 12 - 2 and result.metrics["completed"] == 2


def test_action_limit_cuts_the_episode(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    first = gold_subgoals(task)[0].n_actions or 0
    assert first >= 2
    result = run_episode(ScriptedPlanner(gold_plan(task)), AlfredReplayEnvironment(), task, controller(),
                         max_actions=first - 1)
    assert result.stopped_by is StopReason.BUDGET and not result.success
    assert result.actions == first - 1 and len(result.attempts) == 1
    assert result.attempts[-1].outcome is SubtaskOutcome.CUT


def test_backtrack_rolls_back_a_correct_subtask(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    first = gold_plan(task)[0]
    n = gold_subgoals(task)[0].n_actions or 0
    env = AlfredReplayEnvironment()
    env.reset(task)
    signals = list(env.execute(first))
    assert [s.s for s in signals] == [0] * (n - 1) + [1]
    env.settle(SubtaskOutcome.BACKTRACKED)  # even after its last action: back to its start
    assert env.measure()["completed"] == 0 and env.actions_used == n
    stream = env.execute(first)
    next(stream)
    env.settle(SubtaskOutcome.DONE)  # stopped after one action (a noisy S = 1): not done
    assert list(stream) == []        # a settled stream yields nothing more
    assert env.measure()["completed"] == 0 and env.actions_used == n + 1
    assert len(list(env.execute(first))) == n
    env.settle(SubtaskOutcome.DONE)
    assert env.measure()["completed"] == 1 and env.actions_used == 2 * n + 1


def test_matching_is_case_insensitive_and_needs_the_structure(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    gold = gold_plan(task)[0]
    env = AlfredReplayEnvironment()
    env.reset(task)
    shouted = PlanStep(text="x", action=gold.action.upper(), args=tuple(a.upper() + " " for a in gold.args))
    assert list(env.execute(shouted))[-1].s == 1
    env.settle(SubtaskOutcome.DONE)
    assert env.measure()["completed"] == 1
    free_text = PlanStep(text=gold_plan(task)[1].text)  # no action: not judged, so wrong
    assert all(s.s == 0 for s in env.execute(free_text))


def test_noise_free_signals_are_the_paper_labels(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    env = AlfredReplayEnvironment()
    env.reset(task)
    n = gold_subgoals(task)[0].n_actions or 0
    assert [s.r for s in env.execute(gold_plan(task)[0])] == [0.5 + i / (2 * n) for i in range(1, n + 1)]
    env.settle(SubtaskOutcome.DONE)
    wrong = PlanStep(text="w", action="PickupObject", args=("garbagecan",))
    m = gold_subgoals(task)[1].n_actions or 0
    signals = list(env.execute(wrong))
    assert [s.r for s in signals] == [0.5 - i / (2 * m) for i in range(1, m + 1)]
    assert all(s.s == 0 for s in signals)


def noisy_trace(task: TaskRecord, seed: int) -> list[tuple[int, float]]:
    env = AlfredReplayEnvironment(noise=SignalNoise(s_flip=0.2, r_std=0.1), seed=seed)
    env.reset(task)
    out = []
    for step in gold_plan(task):
        out += [(s.s, s.r) for s in env.execute(step)]
        env.settle(SubtaskOutcome.EXHAUSTED)
    return out


def test_noise_is_deterministic_per_seed(alfred_task_one: TaskRecord) -> None:
    a, b = noisy_trace(alfred_task_one, 7), noisy_trace(alfred_task_one, 7)
    assert a == b
    assert a != noisy_trace(alfred_task_one, 8)
    assert all(0.0 <= r <= 1.0 for _, r in a)
    assert any(s == 1 for s, _ in a[:-1])  # some S flipped before the last action (p = 0.2)


def noisy_episodes(tasks: list[TaskRecord], seed: int) -> dict[str, tuple]:
    out = {}
    for task in tasks:
        env = AlfredReplayEnvironment(noise=SignalNoise(s_flip=0.05, r_std=0.15), seed=seed)
        r = run_episode(ScriptedPlanner(gold_plan(task)), env, task, controller())
        out[task.source_id] = (r.actions, r.replans, r.metrics["completed"],
                               [(a.outcome, a.actions, a.reason) for a in r.attempts])
    return out


def test_noisy_episodes_are_deterministic_per_seed_in_any_order(alfred_tasks: list[TaskRecord]) -> None:
    forward = noisy_episodes(alfred_tasks, 3)
    assert forward == noisy_episodes(alfred_tasks, 3)
    assert forward == noisy_episodes(list(reversed(alfred_tasks)), 3)  # the RNG is seeded per (seed, task)
    assert forward != noisy_episodes(alfred_tasks, 4)
    # The noise is strong enough to make the controller backtrack some correct subtasks.
    assert any(replans for _, replans, _, _ in forward.values())


def test_invalid_use_is_rejected(alfred_task_one: TaskRecord) -> None:
    env = AlfredReplayEnvironment()
    with pytest.raises(RuntimeError):
        env.execute(gold_plan(alfred_task_one)[0])
    with pytest.raises(ValueError):
        env.reset(replace(alfred_task_one, dataset=Dataset.R2R))
    env.reset(alfred_task_one)
    env.execute(gold_plan(alfred_task_one)[0])
    with pytest.raises(RuntimeError):
        env.execute(gold_plan(alfred_task_one)[0])
    with pytest.raises(ValueError):
        SignalNoise(s_flip=1.5)
    with pytest.raises(ValueError):
        AlfredReplayEnvironment(failure_budget=0)


def test_strict_success_needs_every_executed_subtask_to_be_the_next_gold_one(alfred_task_one: TaskRecord) -> None:
    task = alfred_task_one
    gold = run_episode(ScriptedPlanner(gold_plan(task)), AlfredReplayEnvironment(), task, controller())
    assert gold.metrics["strict_success"] and gold.metrics["wrong_attempts"] == 0
    # corrected after a backtrack: loose success, not strict (the wrong subtask ran before the correction)
    plan, correct = wrong_at(task, 2)
    corrected = run_episode(ScriptedPlanner(plan, {2: correct}), AlfredReplayEnvironment(), task, controller())
    assert corrected.success and not corrected.metrics["strict_success"] and corrected.metrics["wrong_attempts"] == 1
    # without backtracking, an extra wrong step inserted before the gold one: the gold sequence is an
    # ordered subsequence of the plan, so the loose SR counts it, the strict one does not
    extra = [*gold_plan(task)[:2], PlanStep(text="go to the garbage can", action="GotoLocation",
                                            args=("garbagecan",)), *gold_plan(task)[2:]]

    class Inserting(ScriptedPlanner):
        def next(self, task_text: str, caption: str | None, history: Sequence[PlanStep],
                 last_subtask: PlanStep | None) -> PlanStep:
            return self.script[len(history)] if len(history) < len(self.script) else PlanStep(text="", done=True)

    loose = run_episode(Inserting(extra), AlfredReplayEnvironment(), task, controller(backtracking=False))
    assert loose.success and loose.metrics["SR"] == 1.0
    assert not loose.metrics["strict_success"] and loose.metrics["wrong_attempts"] == 1


def test_the_signal_is_labelled_oracle_or_by_its_noise() -> None:
    assert AlfredReplayEnvironment().noise.label() == "oracle"
    assert SignalNoise(0.02, 0.1).label(seed=3) == "noisy s_flip=0.02 r_std=0.1 seed=3"
    assert SignalNoise().oracle and not SignalNoise(0.0, 0.05).oracle
