"""The EventNav episode loop: plan a subtask, execute it action by action, let the backtracking
controller decide, and plan the next one or re-plan the failing one (paper sections 5.1-5.3).

Per subtask:
- DONE (S = 1): the subtask joins the history H and the planner is asked for the next one.
- BACKTRACK (R < x or W falls): the environment rolls back to the subtask's start (actions spent
  still count for the path length) and the planner re-plans it with the same history, told which
  subtask failed and why.
- EXHAUSTED (the environment's action stream for it ended without a decision; with backtracking
  disabled this is how a failing subtask ends): the agent cannot tell it failed, so the subtask
  joins the history and the planner continues with the next one, as the no-backtracking ablation does.

The episode ends when the planner says done, or at `max_subtasks` executed subtasks (re-plans
included), or at `max_actions` primitive actions (the subtask running then is cut).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from kg_schema.records import TaskRecord
from services.agent.backtracking import BacktrackingController, Decision, Verdict
from services.agent.environments.base import Environment, SubtaskOutcome
from services.agent.plan import Planner, PlanStep

__all__ = ["EpisodeResult", "PlanStep", "Planner", "StopReason", "SubtaskAttempt", "run_episode"]


class StopReason(StrEnum):
    PLANNER_DONE = "planner_done"
    MAX_SUBTASKS = "max_subtasks"
    MAX_ACTIONS = "max_actions"


@dataclass(frozen=True)
class SubtaskAttempt:
    step: PlanStep
    outcome: SubtaskOutcome
    actions: int                 # primitive actions this attempt consumed
    reason: str | None = None    # the controller's reason for DONE/BACKTRACK
    replan: bool = False         # planned by `replan` after a backtrack


@dataclass
class EpisodeResult:
    task_id: str
    environment: str
    attempts: list[SubtaskAttempt] = field(default_factory=list)  # every executed subtask, in order
    history: list[PlanStep] = field(default_factory=list)         # the effective plan (H at the end)
    replans: int = 0
    actions: int = 0
    stopped_by: StopReason = StopReason.PLANNER_DONE
    success: bool = False
    metrics: dict[str, Any] = field(default_factory=dict)         # the environment's `measure()`

    @property
    def planned(self) -> list[PlanStep]:
        """Every subtask the planner proposed and the agent executed, failed ones included."""
        return [a.step for a in self.attempts]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready; `environment` names where the episode ran (e.g. the ALFRED subgoal replay)."""
        return asdict(self)


def run_episode(planner: Planner, env: Environment, task: TaskRecord, controller: BacktrackingController,
                *, max_subtasks: int = 50, max_actions: int = 1000) -> EpisodeResult:
    """Run one task to the end; see the module docstring for the rules."""
    if max_subtasks < 1 or max_actions < 1:
        raise ValueError("max_subtasks and max_actions must be >= 1")
    obs = env.reset(task)
    result = EpisodeResult(task_id=task.source_id, environment=env.name)
    history = result.history
    step = planner.next(obs.task, obs.caption, tuple(history), None)
    is_replan = False

    while True:
        if step.done:
            result.stopped_by = StopReason.PLANNER_DONE
            break
        if len(result.attempts) >= max_subtasks:
            result.stopped_by = StopReason.MAX_SUBTASKS
            break
        if env.actions_used >= max_actions:
            result.stopped_by = StopReason.MAX_ACTIONS
            break

        outcome, decision, spent = _execute(env, step, controller, max_actions)
        env.settle(outcome)
        reason = decision.reason.value if decision is not None and decision.reason is not None else None
        result.attempts.append(SubtaskAttempt(step, outcome, spent, reason, is_replan))

        if outcome is SubtaskOutcome.CUT:
            result.stopped_by = StopReason.MAX_ACTIONS
            break
        obs = env.observation()
        last = history[-1] if history else None
        if outcome is SubtaskOutcome.BACKTRACKED:
            result.replans += 1
            step = planner.replan(obs.task, obs.caption, tuple(history), last, step, reason or "")
            is_replan = True
        else:
            history.append(step)
            step = planner.next(obs.task, obs.caption, tuple(history), step)
            is_replan = False

    result.actions = env.actions_used
    result.metrics = env.measure()
    result.success = bool(result.metrics.get("success", False))
    return result


def _execute(env: Environment, step: PlanStep, controller: BacktrackingController,
             max_actions: int) -> tuple[SubtaskOutcome, Decision | None, int]:
    """Feed the subtask's per-action signals to the controller until it decides or the stream ends."""
    controller.reset()
    before = env.actions_used
    decision: Decision | None = None
    outcome = SubtaskOutcome.EXHAUSTED
    stream = env.execute(step)
    try:
        for signal in stream:
            decision = controller.observe(signal.s, signal.r)
            if decision.verdict is Verdict.DONE:
                outcome = SubtaskOutcome.DONE
                break
            if decision.verdict is Verdict.BACKTRACK:
                outcome = SubtaskOutcome.BACKTRACKED
                break
            if env.actions_used >= max_actions:
                outcome = SubtaskOutcome.CUT
                break
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    return outcome, decision, env.actions_used - before
