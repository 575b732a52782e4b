"""Reference points of the plan evaluation that are not planner policies.

- `nearest-goal` (measured peer): copy the plan of the train goal most similar to this one (MiniLM
  cosine over the kg_api task index), subgoal by subgoal; no grounding, no composition.
- `oracle-mode-plan` (ORACLE calibration): the evaluated goal's gold `pddl_params` (task type,
  object, receptacle, movable receptacle, lamp, sliced), then the most common train plan among train
  trajectories with the same params. It reads the answer's labels, so it is a ceiling of "parse the
  goal, then copy", not a method.
- `OracleFrameKg` (ORACLE ablation): the kg policy with the gold params as its frame, to show what the
  goal reading costs.
- `NoNamedSourceKg` (ablation, `--no-named-source`): the kg policy with the named source dropped from
  its frame, to measure what "the pillow from the sofa" adds.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

from kg_schema.records import Subgoal, Subtask
from services.kg_api.client import AsyncKgApiClient
from services.planner.alfred.grounding import TaskFrame
from services.planner.alfred.plan_model import AlfredPlanModel
from services.planner.alfred.templates import describe
from services.planner.policies.base import Decision, PlanContext
from services.planner.policies.kg import KgPolicy
from services.planner.schemas import Candidate

NEAREST_GOAL = "nearest-goal"
ORACLE_MODE_PLAN = "oracle-mode-plan"


def gold_frame(traj: dict[str, Any]) -> TaskFrame:
    """ALFRED's own reading of a trajectory's goal (`pddl_params`) as a TaskFrame."""
    p = traj.get("pddl_params") or {}

    def arg(key: str) -> str | None:
        value = str(p.get(key) or "").strip().lower()
        return value or None

    return TaskFrame(task_type=str(traj.get("task_type", "")), obj=arg("object_target"), recep=arg("parent_target"),
                     mrecep=arg("mrecep_target"), toggle=arg("toggle_target"), sliced=bool(p.get("object_sliced")))


class NearestGoalCopy:
    name = NEAREST_GOAL

    def __init__(self, client: AsyncKgApiClient) -> None:
        self.client = client
        self._plans: dict[str, list[Subtask]] = {}

    async def plan_for(self, task: str) -> list[Subtask]:
        if task not in self._plans:
            hits = (await self.client.retrieve_start(task, k=1, mode="separate", dataset="alfred")).hits
            steps: list[Subtask] = []
            if hits:
                detail = await self.client.task(hits[0].task.uid)
                steps = [Subtask(s.text, s.event.action, tuple(s.event.args or ())) for s in detail.steps]
            self._plans[task] = steps
        return self._plans[task]

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        return _next_of(await self.plan_for(ctx.task), ctx)


class OracleModePlan:
    name = ORACLE_MODE_PLAN

    def __init__(self, train: Iterable[tuple[TaskFrame, tuple[Subgoal, ...]]], frames: dict[str, TaskFrame]) -> None:
        by_frame: dict[TaskFrame, Counter[tuple[Subgoal, ...]]] = defaultdict(Counter)
        for frame, plan in train:
            by_frame[frame][plan] += 1
        # Most common plan, ties broken by the plan itself so the baseline is deterministic.
        self.plans = {f: min(c.items(), key=lambda kv: (-kv[1], kv[0]))[0] for f, c in by_frame.items()}
        self.frames = frames

    async def decide(self, ctx: PlanContext, candidates: Sequence[Candidate]) -> Decision:
        frame = self.frames.get(ctx.task)
        plan = self.plans.get(frame) if frame is not None else None
        return _next_of([Subtask(describe(a, args), a, args) for a, args in plan or ()], ctx)


class OracleFrameKg(KgPolicy):
    def __init__(self, plan_model: AlfredPlanModel | None, frames: dict[str, TaskFrame], max_steps: int = 30,
                 **weights: Any) -> None:
        # goal_k is taken and unused for the frame: the gold frame replaces the goal's reading.
        super().__init__(plan_model, max_steps=max_steps, **weights)
        self.frames = frames

    def frame(self, ctx: PlanContext, model: AlfredPlanModel) -> TaskFrame:
        return self.frames.get(ctx.task) or model.ground(ctx.task, ctx.scene)


class NoNamedSourceKg(KgPolicy):
    def frame(self, ctx: PlanContext, model: AlfredPlanModel) -> TaskFrame:
        return replace(super().frame(ctx, model), source=None)


def _next_of(plan: Sequence[Subtask], ctx: PlanContext) -> Decision:
    i = len(ctx.history)
    if i >= len(plan) or any(plan[i].same_as(f) for f in ctx.failures):
        return Decision(None)  # a copied plan has no second idea for a failed step
    return Decision(plan[i])
