"""The EventNav episode engine: plan a subtask, execute it action by action, let the backtracking
controller decide, and plan the next one or re-plan the failing one (paper sections 5.1-5.3). One
loop for every environment (services.agent.environments: the ALFRED subgoal replay, navigation on
the Matterport3D graphs).

Per subtask, each of the small model's signals (S, R) goes to the `BacktrackingController`:
- DONE (S = 1): the subtask joins the history H and the planner is asked for the next one;
- BACKTRACK (R < x, or R fell W times in a row): the environment rolls back by its retry rule (the
  actions spent still count) and the planner re-plans the subtask with the same history, told which
  subtask failed and why;
- STOPPED (the model stopped where it stands): the episode ends there;
- EXHAUSTED (the environment's action stream ended without a decision; with backtracking disabled
  this is how a failing subtask ends): the agent cannot tell it failed, so the subtask joins the
  history and the planner continues, as the no-backtracking ablation does;
- CUT (the action budget is spent: the environment's own, or `max_actions`): the episode ends. The
  budget is judged before a backtrack: one firing on the last action has nothing to retry with.
The episode ends when the planner says done, at STOPPED or CUT, or after `max_subtasks` executed
subtasks (re-plans included). `max_backtracks` K (not the paper's; None: no limit): after K
backtracks the controller's priority 2 is off for the rest of the episode (S still ends subtasks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any, TypeVar

from services.agent.backtracking import BacktrackingController, Decision, Verdict
from services.agent.environments.base import Environment, SubtaskOutcome
from services.agent.plan import Planner, PlanStep

__all__ = ["EpisodeResult", "PlanStep", "Planner", "StopReason", "SubtaskAttempt", "run_episode"]

E = TypeVar("E")


class StopReason(StrEnum):
    PLANNER_DONE = "planner_done"
    STOP = "stop"                   # the model stopped
    BUDGET = "budget"               # the action budget is spent
    MAX_SUBTASKS = "max_subtasks"


@dataclass(frozen=True)
class SubtaskAttempt:
    step: PlanStep
    outcome: SubtaskOutcome
    actions: int                     # primitive actions this attempt made (walking back not included)
    decisions: int = 0               # the model's decisions in it (its actions and a final stop)
    reason: str | None = None        # the controller's reason for a BACKTRACK
    replan: bool = False             # planned by `replan` after a backtrack
    walked_back: int = 0             # actions spent returning after its backtrack
    readings: tuple[float, ...] = ()  # R after each of its actions

    @property
    def subtask(self) -> str:
        return self.step.text


@dataclass
class EpisodeResult:
    task_id: str
    environment: str
    attempts: list[SubtaskAttempt] = field(default_factory=list)  # every executed subtask, in order
    history: list[PlanStep] = field(default_factory=list)         # the effective plan (H at the end)
    backtracks: int = 0
    replans: int = 0
    actions: int = 0
    stopped_by: StopReason = StopReason.PLANNER_DONE
    success: bool = False
    metrics: dict[str, Any] = field(default_factory=dict)         # the environment's `measure()`
    trajectory: list[str] = field(default_factory=list)           # where the agent went (environments with places)
    rewound: int = 0                                               # actions of an end-of-episode rewind

    @property
    def planned(self) -> list[PlanStep]:
        """Every subtask the planner proposed and the agent executed, failed ones included."""
        return [a.step for a in self.attempts]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready; `environment` names where the episode ran (e.g. the ALFRED subgoal replay)."""
        return asdict(self)


def run_episode(planner: Planner, env: Environment[E], episode: E, controller: BacktrackingController, *,
                max_subtasks: int = 50, max_actions: int | None = None,
                max_backtracks: int | None = None) -> EpisodeResult:
    """Run one episode to the end; see the module docstring for the rules."""
    if max_subtasks < 1 or (max_actions is not None and max_actions < 1):
        raise ValueError("max_subtasks and max_actions must be >= 1")
    if max_backtracks is not None and max_backtracks < 0:
        raise ValueError(f"max_backtracks must be >= 0, got {max_backtracks}")
    obs = env.reset(episode)
    result = EpisodeResult(task_id=obs.episode_id, environment=env.name)
    history = result.history
    live = controller  # once the backtracks reach max_backtracks: one that judges S only
    step = planner.next(obs.task, obs.caption, (), None)
    is_replan = False
    last: SubtaskOutcome | None = None

    while True:
        if step.done:
            result.stopped_by = StopReason.PLANNER_DONE
            break
        if _spent(env, max_actions):
            result.stopped_by = StopReason.BUDGET
            break
        if len(result.attempts) >= max_subtasks:
            result.stopped_by = StopReason.MAX_SUBTASKS
            break
        if max_backtracks is not None and result.backtracks >= max_backtracks and live is controller:
            live = controller.judging_s_only()

        before = env.actions_used
        outcome, decision, decisions, readings = _execute(env, step, live, max_actions)
        spent = env.actions_used - before
        settled = env.settle(outcome)
        last = outcome
        reason = decision.reason.value if decision is not None and decision.reason is not None else None
        result.attempts.append(SubtaskAttempt(step, outcome, spent, decisions, reason, is_replan,
                                              settled.walked_back, readings))
        if outcome is SubtaskOutcome.STOPPED:
            result.stopped_by = StopReason.STOP
            break
        if outcome is SubtaskOutcome.CUT:
            result.stopped_by = StopReason.BUDGET
            break
        obs = env.observation()
        done_last = history[-1] if history else None
        if outcome is SubtaskOutcome.BACKTRACKED:
            result.backtracks += 1
            result.replans += 1
            step = planner.replan(obs.task, obs.caption, tuple(history), done_last, step, reason or "")
            is_replan = True
        else:
            history.append(step)
            step = planner.next(obs.task, obs.caption, tuple(history), step)
            is_replan = False

    finish = env.finish(last)
    result.rewound = finish.rewound
    result.trajectory = list(finish.trajectory)
    result.actions = env.actions_used
    result.metrics = env.measure()
    result.success = bool(result.metrics.get("success", result.metrics.get("SR", False)))
    return result


def _spent(env: Environment[Any], max_actions: int | None) -> bool:
    return env.actions_left == 0 or (max_actions is not None and env.actions_used >= max_actions)


def _execute(env: Environment[Any], step: PlanStep, controller: BacktrackingController, max_actions: int | None,
             ) -> tuple[SubtaskOutcome, Decision | None, int, tuple[float, ...]]:
    """Feed the subtask's per-action signals to the controller until it decides, the model stops,
    the budget ends or the stream ends: (outcome, the deciding decision, decisions, readings)."""
    controller.reset()
    decision: Decision | None = None
    outcome = SubtaskOutcome.EXHAUSTED
    decisions = 0
    readings: list[float] = []
    stream = env.execute(step)
    try:
        for signal in stream:
            decisions += 1
            if signal.stop:
                outcome = SubtaskOutcome.STOPPED
                break
            if signal.moved:
                readings.append(signal.r)
            decision = controller.observe(signal.s, signal.r)
            if decision.verdict is Verdict.DONE:
                outcome = SubtaskOutcome.DONE
                break
            if _spent(env, max_actions):
                # Nothing is left to retry with: the budget ends the attempt, not R (no re-plan).
                outcome = SubtaskOutcome.CUT
                if decision.verdict is Verdict.BACKTRACK:
                    decision = None
                break
            if decision.verdict is Verdict.BACKTRACK:
                outcome = SubtaskOutcome.BACKTRACKED
                break
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    return outcome, decision, decisions, tuple(readings)
